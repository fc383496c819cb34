"""Logging for the CLI and the service: a level, and text or JSON lines on stderr.

`setup(level, fmt)` configures the root logger once per process. JSON lines carry the
time, level, logger and message, plus any `extra` fields a caller passes and the
request id of the HTTP request being served (`request_id`, a context variable the
service sets per request), so a log shipper can join a request's lines. With JSON the
CLI's own lines on stderr (progress, the one error line) and Python's warnings are JSON
objects too (`console`, `logging.captureWarnings`): stderr is all JSON.
"""

from __future__ import annotations

import contextvars
import json
import logging
import sys
import time

LEVELS = ("debug", "info", "warning", "error")
FORMATS = ("text", "json")

request_id: contextvars.ContextVar[str | None] = contextvars.ContextVar("request_id", default=None)

# LogRecord attributes that are not `extra` fields.
_STANDARD = set(vars(logging.LogRecord("", 0, "", 0, "", None, None))) | {"message", "asctime"}


class JsonFormatter(logging.Formatter):
    """One JSON object per line: ts, level, logger, msg, request_id, extras, exc."""

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, object] = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        rid = request_id.get()
        if rid is not None:
            out["request_id"] = rid
        for k, v in vars(record).items():
            if k not in _STANDARD and not k.startswith("_"):
                out[k] = v if isinstance(v, (str, int, float, bool, type(None))) else str(v)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, ensure_ascii=False)


class _TextFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        rid = request_id.get()
        return f"{line} [{rid}]" if rid is not None else line


_format = {"fmt": "text"}


def console(
    text: str, level: str = "info", logger: str = "tsuya", msg: str | None = None, **fields
):
    """A line the CLI prints on stderr whatever the log level (a frame done, the one error
    line): `text` as it is, or with the JSON format one JSON object whose `msg` is `msg`
    (default: `text`) and which carries `fields`."""
    if _format["fmt"] == "json":
        rec = logging.LogRecord(
            logger, getattr(logging, level.upper()), "", 0, msg or text, None, None
        )
        rec.__dict__.update(fields)
        text = JsonFormatter().format(rec)
    print(text, file=sys.stderr, flush=True)


def setup(level: str = "warning", fmt: str = "text") -> None:
    """Configure the root logger: `level` one of LEVELS, `fmt` one of FORMATS."""
    if level not in LEVELS:
        raise ValueError(f"log level must be one of {', '.join(LEVELS)}, not {level!r}")
    if fmt not in FORMATS:
        raise ValueError(f"log format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        JsonFormatter()
        if fmt == "json"
        else _TextFormatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    )
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level.upper())
    _format["fmt"] = fmt
    logging.captureWarnings(fmt == "json")
