"""Nominal machine data of the drill arm (SPEC 1): the typed plant parameters (``params``) that
both the plant simulator (drillarm_plant) and the controller model (drillarm_control) use.
Pure Python; imports no other drillarm package."""
