"""The service's state below HTTP: the job table and its state machine (`store`, on SQLite or
PostgreSQL), assets, submission and finalising (`submit`), the dispatcher that keeps the
queue in step with the table (`dispatch`), the reaper and the retention sweeper (`reaper`),
the background loop that runs them in every process (`loop`), the change feed that SSE
streams wait on (`feed`) and the render worker (`worker`). Nothing here imports FastAPI."""
