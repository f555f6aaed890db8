"""Where a sweep's study lives: Optuna storage (SQLite by default, a journal file, or a database
server), opened so that several processes can create and share one study. A database storage
carries Optuna's trial heartbeats: a trial whose heartbeat is older than the grace period is taken
for dead, failed, and queued again by `retry_callback` (sweep/workers.py beats and reaps)."""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

from .space import optuna_module

DEFAULT_GRACE_S = 120
MAX_RETRY = 3  # a trial that kills its process every time is FAIL after this many retries


def heartbeat_interval(grace_period: int) -> int:
    """Seconds between two heartbeats: four fit in the grace period, so that a live worker held up
    (a loaded machine, a slow database) for one or two of them is not taken for dead."""
    return max(1, grace_period // 4)


def retry_callback():
    """Optuna's own: a trial failed for want of heartbeats comes back as a WAITING copy (same
    params; its history in the copy's system attrs), which the next `ask` of any worker takes."""
    return optuna_module().storages.RetryHeartbeatStaleTrialCallback(max_retry=MAX_RETRY)


def hide_password(url: str) -> str:
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001  (not an SQLAlchemy URL: show it as given)
        return url


def open_storage(url: str | None, out: Path, grace_period: int = DEFAULT_GRACE_S):
    """The study's storage: None -> SQLite file DIR/study.db; "journal:PATH" -> Optuna's
    JournalStorage on that file (for a shared file system; no heartbeats of its own, see
    sweep/workers.py); "sqlite:///...", "postgresql://..." (psycopg 3), "mysql://..." -> RDBStorage
    with heartbeats every heartbeat_interval(grace_period) s. Anything that cannot be opened is a
    one-line ValueError."""
    optuna = optuna_module()
    if url is None:
        url = f"sqlite:///{(Path(out) / 'study.db').absolute()}"
    shown = hide_password(url)
    where = f"--storage {shown}"
    if url.startswith("journal:"):
        path = Path(url[len("journal:"):])
        if not str(path) or str(path) == ".":
            raise ValueError(f"{where}: journal needs a file, e.g. journal:/shared/sweep.log")
        if not path.absolute().parent.is_dir():
            raise ValueError(f"{where}: directory {path.absolute().parent} does not exist")
        try:
            from optuna.storages.journal import JournalFileBackend

            return optuna.storages.JournalStorage(JournalFileBackend(str(path)))
        except Exception as e:  # noqa: BLE001
            raise ValueError(f"{where}: cannot open the journal ({one_line(e)})") from None
    scheme = url.split(":", 1)[0].split("+", 1)[0].lower()
    if "://" not in url or scheme not in ("sqlite", "postgresql", "mysql", "oracle", "mssql"):
        raise ValueError(f"{where}: expected sqlite:///FILE, postgresql://USER@HOST/DB, mysql://USER@HOST/DB "
                         "or journal:FILE")
    engine = {"connect_args": {"timeout": 60}} if scheme == "sqlite" else {"pool_pre_ping": True}
    for attempt in range(5):
        try:
            with _creation_lock(url if scheme == "sqlite" else None):
                return optuna.storages.RDBStorage(url, engine_kwargs=engine,
                                                  heartbeat_interval=heartbeat_interval(grace_period),
                                                  grace_period=grace_period,
                                                  heartbeat_stale_trial_callback=retry_callback())
        except Exception as e:  # noqa: BLE001  (SQLAlchemy, driver and Optuna errors alike)
            msg = one_line(e)
            # another process creating the schema at the same moment: its tables or its
            # alembic_version row appear under us; once it has finished, opening succeeds
            racing = ("already exists", "locked", "UNIQUE constraint", "IntegrityError", "Duplicate")
            if attempt < 4 and any(r in msg for r in racing):
                time.sleep(0.5 + attempt)
                continue
            if isinstance(e, ModuleNotFoundError):
                extra = " (pip install 'oc_mappo_jax[postgres]')" if scheme == "postgresql" else ""
                msg = f"the database driver is not installed{extra} ({msg})"
            raise ValueError(f"{where}: cannot open it: {msg}") from None
    raise AssertionError("unreachable")


@contextlib.contextmanager
def _creation_lock(sqlite_url: str | None):
    """Serialises schema creation between processes on one machine. Optuna creates the tables
    and stamps alembic_version without a transaction spanning both, so two processes opening
    a fresh SQLite file at once can collide; an exclusive lock on FILE.lock beside it makes the
    second wait until the first has finished. Other databases are left to their own locking."""
    path = sqlite_url.split(":///", 1)[1] if sqlite_url and ":///" in sqlite_url else ""
    if not path or path == ":memory:" or not Path(path).absolute().parent.is_dir():
        yield
        return
    try:
        import fcntl
    except ImportError:  # not POSIX: fall back on the retry loop alone
        yield
        return
    with open(f"{path}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0] if text else ''}".strip()
