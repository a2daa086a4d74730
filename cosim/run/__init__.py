"""Running systems of FMUs: system definitions, the master, scenarios, SSP, metrics."""
