"""Electro-hydraulic drill-arm plant simulator (slew motor + worm gear, pitch cylinder +
linkage), the scenarios and the plant node. The nominal parameters are in drillarm_description."""
