"""Makes ``tests`` and ``benches`` importable as packages from the repository root."""
