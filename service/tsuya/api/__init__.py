"""The HTTP API, /v1: one router per resource (`health`, `assets`, `jobs`, `artifacts`,
`preview`), each declaring its auth once and reaching the process's services through typed
dependencies (`deps`); request and response models (`schemas`); JSON body checks
(`bodies`); the error shape (`handlers`); the request id, access log, last-resort 500 and
body limits (`middleware`); fair shares per token (`fairness`); connection timeouts and
bounds (`http`); Prometheus (`metrics`). The routes call `tsuya.jobs`; `tsuya.server` puts
the app together."""
