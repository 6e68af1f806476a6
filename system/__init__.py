"""heactv.system: the co-simulation master, the SSP system description and the CLI."""
