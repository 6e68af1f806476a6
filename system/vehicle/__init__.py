"""heactv.system.vehicle: the HEACTV scenario (tables, default and plain systems, estimator timing, summary)."""
