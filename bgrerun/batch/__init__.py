"""Many recordings at once: jobs (:mod:`~bgrerun.batch.jobs`), the per-job worker
(:mod:`~bgrerun.batch.worker`), the local-pool and Ray engines
(:mod:`~bgrerun.batch.engines`), the resumable index (:mod:`~bgrerun.batch.index`) and the
runner that ties them together (:mod:`~bgrerun.batch.run`). Above the library
(:mod:`bgrerun.api`), the report and annotation; below the CLI.
"""
