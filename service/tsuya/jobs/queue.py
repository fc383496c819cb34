"""The queue (Huey): only a delivery mechanism. A message is `render_chunk(job_id, idx,
attempt)`; the job table decides whether it is still wanted (`Store.claim`). Messages may be
lost (Redis restarted without persistence, a process killed mid-send) or repeated; the
dispatcher makes up for both.

SqliteHuey in the storage folder by default (one machine), RedisHuey with `redis_url`.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager

from ..errors import Unavailable

# The worker process sets this: the function a dequeued message runs.
_HANDLER: Callable[[str, int, int], None] | None = None


def render_chunk(job_id: str, idx: int, attempt: int = 1) -> None:
    """The Huey task: hand the message to this process's worker."""
    if _HANDLER is None:
        raise RuntimeError("render_chunk runs only in a `tsuya worker` process")
    _HANDLER(job_id, idx, attempt)


def set_handler(fn: Callable[[str, int, int], None] | None) -> None:
    global _HANDLER
    _HANDLER = fn


def make_queue(settings):
    """The Huey instance, with its `render_chunk` task."""
    if settings.redis_url:
        from huey import RedisHuey
        from redis import ConnectionPool

        pool = ConnectionPool.from_url(
            settings.redis_url,
            socket_connect_timeout=2,
            socket_timeout=5,
            health_check_interval=10,
        )
        h = RedisHuey(
            settings.queue_name,
            connection_pool=pool,
            results=False,
            blocking=True,
            read_timeout=1,
        )
    else:
        from huey import SqliteHuey

        settings.storage.mkdir(parents=True, exist_ok=True)
        h = SqliteHuey(
            settings.queue_name, filename=str(settings.queue_path), results=False, timeout=60
        )
    h.render_chunk = h.task(name="render_chunk", retries=0)(render_chunk)
    return h


@contextmanager
def _errors():
    try:
        yield
    except Exception as e:  # redis.ConnectionError, TimeoutError, sqlite errors
        raise Unavailable("queue", f"the queue cannot be reached ({type(e).__name__})") from None


def send(queue, job_id: str, idx: int, attempt: int) -> None:
    """Put one message on the queue; Unavailable when it cannot be reached."""
    with _errors():
        queue.render_chunk(job_id, idx, attempt)


def pending(queue) -> int:
    """Messages waiting in the queue; Unavailable when it cannot be reached."""
    with _errors():
        return int(queue.pending_count())


def ping(queue) -> None:
    """Raises Unavailable when the queue cannot be reached."""
    with _errors():
        conn = getattr(queue.storage, "conn", None)
        if conn is not None and hasattr(conn, "ping"):
            conn.ping()
        else:
            queue.pending_count()
