"""Benchmarks run by ``headrig bench AREA`` (listed in headrig.registry.BENCHES)."""
