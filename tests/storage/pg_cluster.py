"""Moved to ``storage.testing.pg_cluster`` (bench/ uses it too); kept for older imports."""

from storage.testing.pg_cluster import PostgresCluster, PostgresClusterError

__all__ = ["PostgresCluster", "PostgresClusterError"]
