"""The HTTP API, /v1: one router per resource (`health`, `assets`, `jobs`, `artifacts`,
`preview`), each declaring its auth once (`deps`); request and response models
(`schemas`); JSON body checks (`bodies`); the error shape (`handlers`); the request id,
access log and body limits (`middleware`); connection timeouts (`http`); Prometheus
(`metrics`). The routes call `tsuya.jobs`; `tsuya.server` puts the app together."""
