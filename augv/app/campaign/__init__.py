"""Campaigns: scenarios x seeds run on a Dask cluster, rows in Parquet, a report."""
