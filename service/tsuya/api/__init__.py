"""The HTTP job service: FastAPI routes (`app`), the job table (`store`), the Huey queue,
workers and previews (`engine`), Prometheus metrics (`metrics`)."""
