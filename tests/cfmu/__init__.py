"""heactv's C test FMUs (FMI 2.0 co-simulation): sources and their build, see build.py."""
