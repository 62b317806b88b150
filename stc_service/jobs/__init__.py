"""The worker queue: per-frame and per-sequence tasks on Dask distributed.

``tasks`` holds the work itself (plain functions, run on any worker), ``queue`` the
:class:`~stc_service.jobs.queue.WorkerQueue` that schedules them (an embedded
``LocalCluster`` by default, or a scheduler at ``STC_DASK_SCHEDULER``), ``outputs`` the
on-disk results, ``commands`` the CLI functions and ``processor`` the adapter the API uses.
"""
