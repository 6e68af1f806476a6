"""heactv.system.engine: runs any FMI 2.0 co-simulation system; knows no vehicle."""
