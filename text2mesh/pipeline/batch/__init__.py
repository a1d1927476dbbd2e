"""Batch runs on Ray: the job table, the driver and the worker that runs one job."""
