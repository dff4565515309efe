"""Helpers for testing and benchmarking the store (not used by the product at run time).

``pg_cluster.PostgresCluster`` starts a throwaway PostgreSQL server; the storage tests
and ``bench/store.py`` both use it.
"""
