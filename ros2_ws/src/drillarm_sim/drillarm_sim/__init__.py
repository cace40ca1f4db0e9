"""Offline tools on top of the plant, the controllers and the launcher: the offline closed loop
(``simulate``), the PSO tuner (``pso``, ``objective``, ``ahp``, ``tune``) and the paper
reproduction (``reproduce``)."""
