"""heactv.system.studies: validation, accuracy, estimation, bench, sweeps, the monolithic reference."""
