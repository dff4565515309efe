"""Benchmarks and the paper protocol; never imported by the product (core, storage, server)."""
