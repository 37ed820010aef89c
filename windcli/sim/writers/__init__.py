"""Writers of autopilot log formats (``windcli.sim.writers.dataflash``), for synthetic flights."""
