"""Monte-Carlo robustness sweeps: many closed-loop runs over random scenarios inside the
assumptions' bounds (A2: ``|γ(t)| ≤ q``, A3: ``|x_a(0)| ≤ μ``).

Example::

    res = oism.sweep(ctrl, n=10_000, seed=1, x0=oism.Ball(2.0), gamma=oism.RandomSines(1.0))
    res.metrics               # one row per run (pandas DataFrame, else a dict of arrays)
    print(res.summary())      # quantiles and worst cases, with the run_ids to replay
    res.plot()                # histograms of the settled error and of the worst-case cost
    traj = oism.replay(ctrl, res, 1234)   # bit-identical to the sweep's run

The numerics are in Rust (``oism._oism.sweep_runs`` / ``replay_run``): the scenario of a run
depends only on ``(seed, run_id)``, so the metrics are the same whatever the number of threads
(``RAYON_NUM_THREADS``), the chunking, the backend (local or Dask) or an interruption and
resumption from a checkpoint.

Backends
    ``"local"``: the runs go in chunks (at most 256) through one ``sweep_runs`` call each; Rust
    spreads a chunk over all cores with rayon, without the GIL.
    ``"dask"``: the chunks are tasks of a ``dask.distributed`` client (``pip install '.[dask]'``
    in a clone of the repository); each worker runs its chunk with rayon over its machine's cores.

Checkpoint
    ``checkpoint="runs.parquet"`` is a directory: ``_meta.json`` (the sweep's identity: its
    parameters and the SHA-256 of the controller's JSON), ``_lock``, and per finished chunk a
    ``part-<first_run_id>.parquet`` with its record ``part-<first_run_id>.json`` (the part's
    SHA-256 and size, its run_ids and the SHA-256 of the sweep's identity). Each file is written
    atomically (temporary file, fsync, :func:`os.replace`), the record after its part, so a
    part without a record is one whose writer was interrupted. Rerunning the same call after an
    interruption runs only the missing runs; a call with other parameters is refused. Needs
    pyarrow (``pip install '.[pandas]'`` in a clone of the repository).

    On resume every part is checked: its record, its checksum, its sweep identity, that it
    reads as parquet, has the columns of this controller and exactly the run_ids of its record.
    A part that fails is never used: it is renamed ``*.bad`` (kept for inspection; an
    unrecorded part of an interrupted writer is deleted), a :class:`oism.CheckpointWarning`
    says which part and why, and its runs are computed again. A ``_meta.json`` that cannot be
    read is an :class:`oism.InvalidValueError` named ``checkpoint``.

    One writer at a time: ``_lock`` is locked (``flock``, exclusive, non-blocking) for the
    whole call and holds the writer's pid and host; a second sweep on the same directory, in
    this process or another, is refused with an :class:`oism.InvalidValueError` naming the
    holder. The kernel releases the lock when its process ends, even by ``kill -9``, so a
    ``_lock`` file left behind is never stale: the next sweep simply takes it.
"""

from __future__ import annotations

import errno
import hashlib
import importlib
import json
import math
import operator
import os
import pickle
import re
import socket
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

from .. import _files, _oism
from .._errors import CheckpointWarning, InvalidValueError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["Ball", "RandomSines", "SweepResult", "SweepSummary", "WorstCase", "sweep", "replay"]

#: Largest chunk (runs per ``sweep_runs`` call / Dask task).
MAX_CHUNK = 256
#: Version of the checkpoint layout (``_meta.json["format"]``; 2: checksummed parts and a lock).
CHECKPOINT_FORMAT = 2
#: Largest sweep (runs): its bookkeeping alone takes some GB beyond it.
MAX_RUNS = 10**8

_META = "_meta.json"
_LOCK = "_lock"
_PART_RE = re.compile(r"^part-(\d+)\.parquet$")
_FIXED_HEAD = ("run_id", "seed", "max_abs_s", "settled_error")
_FIXED_TAIL = ("worst_cost", "diverged")
_METRICS = ("max_abs_s", "settled_error", "worst_cost")

Columns = dict[str, npt.NDArray[Any]]


# --------------------------------------------------------------------------------------------
# Scenario distributions


def _shown(value: Any) -> str:
    if isinstance(value, int) and abs(value) >= 10**20:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    r = repr(value)
    return r if len(r) <= 80 else r[:77] + "..."


def _real(value: Any, name: str, owner: str) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidValueError(f"{owner}: {name} must be a real number, got {_shown(value)}", name=name)
    try:
        return float(value)
    except OverflowError:
        raise InvalidValueError(
            f"{owner}: {name} must be finite, got {_shown(value)} (beyond the float range)", name=name
        ) from None


def _integer(value: Any, name: str, owner: str) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise InvalidValueError(f"{owner}: {name} must be an integer, got {value!r}", name=name)
    try:
        return operator.index(value)
    except TypeError:
        raise InvalidValueError(f"{owner}: {name} must be an integer, got {_shown(value)}", name=name) from None
    except Exception as e:  # the object's own __index__ raised
        raise InvalidValueError(f"{owner}: {name}: its __index__ raised {e!r}", name=name) from e


def _flag(value: Any, name: str, owner: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"`{name}` must be True or False, got {type(value).__name__} ({_shown(value)})")
    return bool(value)


def _controller(ctrl: Any, owner: str) -> _oism.Controller:
    if not isinstance(ctrl, _oism.Controller):
        raise TypeError(f"`ctrl` must be an oism.Controller, got {type(ctrl).__name__} ({owner})")
    return ctrl


@dataclass(frozen=True)
class Ball:
    """Initial states drawn inside the A3 bound: each plant's ``x_a(0)`` uniform in the ball
    ``|x_a(0)| ≤ mu``.

    Parameters
    ----------
    mu : float
        The radius, finite and > 0 (the controller's μ for runs inside A3).

    Raises
    ------
    InvalidValueError
        If mu is not a finite number > 0.

    Examples
    --------
    >>> oism.Ball(2.0)
    Ball(mu=2.0)
    """

    mu: float

    def __post_init__(self) -> None:
        mu = _real(self.mu, "mu", "Ball")
        if not (math.isfinite(mu) and mu > 0.0):
            raise InvalidValueError(f"Ball: mu must be finite and > 0, got {mu}", name="mu")
        object.__setattr__(self, "mu", mu)


@dataclass(frozen=True)
class RandomSines:
    """Matched uncertainties drawn inside the A2 bound: ``γ(t) = Σ_{j<k} a_j sin(ω_j t + φ_j)``
    with ``Σ_j |a_j| = q`` (so ``|γ(t)| ≤ q``), the split of q uniform on the simplex, each
    ``a_j`` in a uniform random direction of R^m, ``ω_j`` uniform in ``[omega_min, omega_max]``
    (rad/s) and ``φ_j`` uniform in [0, 2π).

    Parameters
    ----------
    q : float
        Σ_j |a_j|, finite and ≥ 0 (the controller's q for runs inside A2).
    k : int, default 3
        Number of sines, ≥ 1.
    omega_min, omega_max : float, default 0.2, 5.0
        Range of the frequencies, rad/s, 0 ≤ omega_min ≤ omega_max.

    Raises
    ------
    InvalidValueError
        If a value is out of range (``.name`` names it).

    Examples
    --------
    >>> oism.RandomSines(1.0, k=2)
    RandomSines(q=1.0, k=2, omega_min=0.2, omega_max=5.0)
    """

    q: float
    k: int = 3
    omega_min: float = 0.2
    omega_max: float = 5.0

    def __post_init__(self) -> None:
        q = _real(self.q, "q", "RandomSines")
        if not (math.isfinite(q) and q >= 0.0):
            raise InvalidValueError(f"RandomSines: q must be finite and >= 0, got {q}", name="q")
        k = _integer(self.k, "k", "RandomSines")
        if k < 1:
            raise InvalidValueError(f"RandomSines: k must be >= 1, got {k}", name="k")
        lo = _real(self.omega_min, "omega_min", "RandomSines")
        hi = _real(self.omega_max, "omega_max", "RandomSines")
        if not (math.isfinite(lo) and lo >= 0.0):
            raise InvalidValueError(
                f"RandomSines: omega_min must be finite and >= 0, got {lo}", name="omega_min"
            )
        if not (math.isfinite(hi) and hi >= lo):
            raise InvalidValueError(
                f"RandomSines: omega_max must be finite and >= omega_min = {lo}, got {hi}",
                name="omega_max",
            )
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "k", k)
        object.__setattr__(self, "omega_min", lo)
        object.__setattr__(self, "omega_max", hi)


# --------------------------------------------------------------------------------------------
# The Rust calls (module level, so Dask workers can import and run them)


def _spec_kwargs(
    seed: int, x0: Ball, gamma: RandomSines, T: Optional[float], settle_time: Optional[float]
) -> dict[str, Any]:
    return dict(
        seed=seed,
        mu=x0.mu,
        q=gamma.q,
        k=gamma.k,
        omega_min=gamma.omega_min,
        omega_max=gamma.omega_max,
        T=T,
        settle_time=settle_time,
    )


def run_chunk(ctrl: Union[_oism.Controller, bytes], run_ids: Sequence[int], spec: Mapping[str, Any]) -> Columns:
    """The metrics of the runs ``run_ids`` (one ``oism._oism.sweep_runs`` call: rayon over
    the local cores, GIL released). ``ctrl`` may be a :class:`oism.Controller` or its pickle
    (``bytes``). This is the task the Dask backend sends to its workers."""
    if isinstance(ctrl, (bytes, bytearray)):
        try:
            ctrl = pickle.loads(ctrl)
        except Exception as e:
            raise InvalidValueError(f"run_chunk: ctrl is bytes that do not unpickle: {e!r}", name="ctrl") from e
    c = _controller(ctrl, "run_chunk")
    out = _oism.sweep_runs(c, [int(i) for i in run_ids], **spec)
    return {key: np.asarray(value) for key, value in out.items()}


# --------------------------------------------------------------------------------------------
# Columns helpers


def _cost_keys(cols: Mapping[str, Any]) -> list[str]:
    keys = [k for k in cols if re.fullmatch(r"cost_\d+", k)]
    return sorted(keys, key=lambda k: int(k[5:]))


def _order(cols: Mapping[str, Any]) -> list[str]:
    return [*_FIXED_HEAD, *_cost_keys(cols), *_FIXED_TAIL]


def _normalise(cols: Mapping[str, Any]) -> Columns:
    out: Columns = {}
    for key in _order(cols):
        v = np.asarray(cols[key])
        if key == "run_id":
            v = v.astype(np.int64, copy=False)
        elif key == "seed":
            v = v.astype(np.uint64, copy=False)
        elif key == "diverged":
            v = v.astype(np.bool_, copy=False)
        else:
            v = v.astype(np.float64, copy=False)
        out[key] = v
    return out


def _concat(parts: Sequence[Columns]) -> Columns:
    keys = _order(parts[0])
    for p in parts[1:]:
        if _order(p) != keys:
            raise InvalidValueError(
                f"checkpoint parts disagree on their columns: {keys} vs {_order(p)}",
                name="checkpoint",
            )
    cols = {k: np.concatenate([p[k] for p in parts]) for k in keys}
    order = np.argsort(cols["run_id"], kind="stable")
    return {k: v[order] for k, v in cols.items()}


def _empty_ids() -> npt.NDArray[np.int64]:
    return np.zeros(0, dtype=np.int64)


# --------------------------------------------------------------------------------------------
# Checkpoint


def _controller_hash(ctrl: Any) -> str:
    """SHA-256 of the controller's JSON (or, failing that, of its pickle)."""
    payload: Any = None
    to_json = getattr(ctrl, "to_json", None)
    if callable(to_json):
        payload = to_json()
    if payload is None:
        try:
            reduced = ctrl.__reduce__()
        except Exception:  # pragma: no cover - reduction failing is unusual
            reduced = None
        if isinstance(reduced, tuple) and len(reduced) >= 2 and isinstance(reduced[1], tuple):
            payload = next((a for a in reduced[1] if isinstance(a, (str, bytes))), None)
    if payload is None:
        payload = pickle.dumps(ctrl)
    if isinstance(payload, str):
        payload = payload.encode()
    return hashlib.sha256(payload).hexdigest()


def _pyarrow() -> tuple[Any, Any]:
    try:
        pa = importlib.import_module("pyarrow")
        pq = importlib.import_module("pyarrow.parquet")
    except ImportError as e:  # pragma: no cover - pyarrow is in the test extra
        raise ImportError(
            "oism.sweep(checkpoint=...) needs pyarrow: pip install '.[pandas]' in a clone of the repository"
        ) from e
    return pa, pq


class _BadPart(Exception):
    """A checkpoint part that fails its checks (the message says why)."""


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _identity_hash(meta: Mapping[str, Any]) -> str:
    """SHA-256 of a sweep's identity (its ``_meta.json`` without the oism version)."""
    ident = {k: v for k, v in meta.items() if k != "oism_version"}
    return _sha256(json.dumps(ident, sort_keys=True).encode())


class _Lock:
    """An exclusive, non-blocking ``flock`` on ``<checkpoint>/_lock`` (released by the kernel if
    the process dies, so never stale), holding the writer's pid and host for the error of a
    second writer."""

    def __init__(self, path: Path) -> None:
        self.path = path
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            self._acquire(fd)
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()} since {stamp}\n".encode())
        self.fd: Optional[int] = fd

    def _acquire(self, fd: int) -> None:
        try:
            if fcntl is not None:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            else:  # pragma: no cover - Windows
                msvcrt = importlib.import_module("msvcrt")
                msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError as e:
            if e.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES, errno.EDEADLK):
                raise InvalidValueError(
                    f"checkpoint {str(self.path.parent)!r}: cannot lock {self.path.name} "
                    f"({e.strerror or e}); the file system does not support locks",
                    name="checkpoint",
                ) from None
            try:
                with open(self.path, "rb") as f:
                    holder = f.read(200).decode("utf-8", "replace").strip() or "unknown"
            except OSError:  # pragma: no cover - e.g. a locked region on Windows
                holder = "unknown"
            raise InvalidValueError(
                f"checkpoint {str(self.path.parent)!r} is being written by another sweep ({holder}); "
                "one writer at a time: wait for it to finish or use another checkpoint path",
                name="checkpoint",
            ) from None

    def release(self) -> None:
        if self.fd is not None:
            fd, self.fd = self.fd, None
            os.close(fd)  # closing the descriptor releases the flock


class _Checkpoint:
    """A directory of parquet part files with their records, ``_meta.json`` and ``_lock``
    (see the module's doc). Holds the lock from creation to :meth:`close`."""

    def __init__(self, path: Union[str, os.PathLike[str]], meta: dict[str, Any], n_plants: int) -> None:
        try:
            self.path = Path(os.fspath(path))
        except TypeError:
            raise TypeError(
                f"`checkpoint` must be a str or os.PathLike, got {type(path).__name__}"
            ) from None
        except Exception as e:  # an os.PathLike whose __fspath__ raises
            raise InvalidValueError(f"sweep: checkpoint: its __fspath__ raised {e!r}", name="checkpoint") from e
        self.pa, self.pq = _pyarrow()
        self.meta = meta
        self.identity = _identity_hash(meta)
        self.n_plants = n_plants
        self.lock: Optional[_Lock] = None
        meta_path = self.path / _META
        try:
            if self.path.exists() and not self.path.is_dir():
                raise InvalidValueError(
                    f"checkpoint {str(self.path)!r} exists and is not a directory", name="checkpoint"
                )
            if not meta_path.exists() and self.path.is_dir() and any(
                p.name != _LOCK for p in self.path.iterdir()
            ):
                raise InvalidValueError(
                    f"checkpoint {str(self.path)!r} is a non-empty directory without {_META}; "
                    "refusing to write into it",
                    name="checkpoint",
                )
            self.path.mkdir(parents=True, exist_ok=True)
            self.lock = _Lock(self.path / _LOCK)
        except InvalidValueError:
            raise
        except (OSError, ValueError) as e:  # ValueError: an embedded NUL byte
            raise InvalidValueError(
                f"checkpoint {str(self.path)!r} cannot be used: {getattr(e, 'strerror', None) or e}",
                name="checkpoint",
            ) from None
        try:
            self._open_meta(meta_path)
            # Temporary files left by a killed writer.
            for stale in self.path.glob(".*.tmp*"):
                try:
                    stale.unlink()
                except OSError:  # pragma: no cover
                    pass
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self.lock is not None:
            self.lock.release()
            self.lock = None

    def _open_meta(self, meta_path: Path) -> None:
        meta = self.meta
        if not meta_path.exists():
            self._atomic_write(meta_path, json.dumps(meta, indent=2, sort_keys=True).encode())
            return
        try:
            old = json.loads(_files.read_bytes(meta_path).decode("utf-8"))
        except (OSError, _files.FileRefused, UnicodeDecodeError, ValueError) as e:
            raise InvalidValueError(
                f"checkpoint {str(self.path)!r}: its {_META} cannot be read ({type(e).__name__}: {e}); "
                "the checkpoint is damaged: delete it or use another checkpoint path",
                name="checkpoint",
            ) from None
        if not isinstance(old, dict):
            raise InvalidValueError(
                f"checkpoint {str(self.path)!r}: its {_META} is not a JSON object; the checkpoint is "
                "damaged: delete it or use another checkpoint path",
                name="checkpoint",
            )
        if old.get("format") != meta["format"]:
            raise InvalidValueError(
                f"checkpoint {str(self.path)!r} has layout format {old.get('format')!r}, this oism "
                f"writes format {meta['format']} (checksummed parts); finish it with the oism "
                "that wrote it, or delete it",
                name="checkpoint",
            )
        diff = {k: (old.get(k), meta[k]) for k in meta if k != "oism_version" and old.get(k) != meta[k]}
        if diff:
            lines = ", ".join(f"{k}: checkpoint has {a!r}, this call {b!r}" for k, (a, b) in diff.items())
            raise InvalidValueError(
                f"checkpoint {str(self.path)!r} belongs to a sweep with other parameters "
                f"({lines}); use another checkpoint path or delete it",
                name="checkpoint",
            )

    def _atomic_write(self, dest: Path, data: bytes) -> None:
        tmp = dest.with_name(f".{dest.name}.tmp{os.getpid()}")
        try:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, dest)
        except OSError as e:  # disk full, permissions: what is written so far stays valid
            raise InvalidValueError(
                f"checkpoint {str(self.path)!r}: cannot write {dest.name} ({e.strerror or e})",
                name="checkpoint",
            ) from None
        finally:
            if tmp.exists():
                tmp.unlink()
        try:  # the rename itself durable (POSIX)
            dfd = os.open(self.path, os.O_RDONLY)
        except OSError:  # pragma: no cover - e.g. Windows
            return
        try:
            os.fsync(dfd)
        except OSError:  # pragma: no cover
            pass
        finally:
            os.close(dfd)

    def parts(self) -> list[Path]:
        found = [(int(m.group(1)), p) for p in self.path.iterdir() if (m := _PART_RE.match(p.name))]
        return [p for _, p in sorted(found)]

    @staticmethod
    def record_of(part: Path) -> Path:
        return part.with_suffix(".json")

    def _check_part(self, part: Path, n: int) -> Columns:
        """The columns of a part that passes every check, else :class:`_BadPart`."""
        try:
            raw = _files.read_bytes(self.record_of(part))
        except FileNotFoundError:
            raise _BadPart("it has no record (its writer was interrupted before recording it)") from None
        except (OSError, _files.FileRefused) as e:
            raise _BadPart(f"its record cannot be read ({e})") from None
        try:
            rec = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as e:
            raise _BadPart(f"its record is not valid JSON ({type(e).__name__}: {e})") from None
        if not isinstance(rec, dict) or not isinstance(rec.get("run_ids"), list):
            raise _BadPart("its record is not a part record")
        if rec.get("sweep") != self.identity:
            raise _BadPart("it belongs to another sweep (its record's sweep identity differs)")
        try:
            data = _files.read_bytes(part)
        except (OSError, _files.FileRefused) as e:
            raise _BadPart(f"it cannot be read ({e})") from None
        if len(data) != rec.get("bytes") or _sha256(data) != rec.get("sha256"):
            raise _BadPart(
                f"its checksum does not match its record ({len(data)} bytes, sha256 "
                f"{_sha256(data)[:16]}..., recorded {rec.get('bytes')} bytes, "
                f"{str(rec.get('sha256'))[:16]}...): the file was changed or damaged"
            )
        try:
            table = self.pq.read_table(self.pa.BufferReader(data))
            got = (table.schema.metadata or {}).get(b"oism.sweep", b"").decode("ascii", "replace")
            cols = _normalise({name: table.column(name).to_numpy() for name in table.column_names})
        except Exception as e:  # pyarrow's ArrowInvalid, a missing column, a bad type
            raise _BadPart(f"it does not read as a part ({type(e).__name__}: {e})") from None
        if got != self.identity:
            raise _BadPart("it belongs to another sweep (its parquet metadata's sweep identity differs)")
        if len(_cost_keys(cols)) != self.n_plants:
            raise _BadPart(f"it has {len(_cost_keys(cols))} cost columns, the controller has {self.n_plants} plants")
        sizes = {v.shape for v in cols.values()}
        ids = cols["run_id"]
        if len(sizes) != 1 or ids.tolist() != rec["run_ids"]:
            raise _BadPart("its run_ids are not those of its record")
        if ids.size == 0 or ids.min() < 0 or ids.max() >= n or np.any(np.diff(ids) <= 0):
            raise _BadPart(f"its run_ids are not increasing ids in [0, {n})")
        return cols

    def _set_aside(self, part: Path, why: str, interrupted: bool) -> None:
        record = self.record_of(part)
        try:
            if interrupted:
                action = "deleted"
                for p in (part, record):
                    p.unlink(missing_ok=True)
            else:
                action = f"renamed {part.name}.bad"
                os.replace(part, part.with_name(part.name + ".bad"))
                if record.exists():
                    os.replace(record, record.with_name(record.name + ".bad"))
        except OSError as e:
            raise InvalidValueError(
                f"checkpoint {str(self.path)!r}: part {part.name} is not usable ({why}) and cannot "
                f"be set aside ({e.strerror or e})",
                name="checkpoint",
            ) from None
        warnings.warn(
            f"checkpoint {str(self.path)!r}: part {part.name} is not used: {why}; {action}, its "
            "runs are computed again",
            CheckpointWarning,
            stacklevel=4,
        )

    def read(self, n: int) -> Optional[Columns]:
        """The columns of the parts that pass their checks (the others are set aside with a
        :class:`oism.CheckpointWarning`)."""
        parts = []
        names = set()
        for p in self.parts():
            names.add(self.record_of(p).name)
            try:
                parts.append(self._check_part(p, n))
            except _BadPart as e:
                self._set_aside(p, str(e), interrupted=not self.record_of(p).exists())
        # Records without a part (the part was deleted): stale.
        for rec in self.path.glob("part-*.json"):
            if rec.name not in names:
                rec.unlink(missing_ok=True)
        if not parts:
            return None
        cols = _concat(parts)
        ids = cols["run_id"]
        if ids.size > 1 and np.any(ids[1:] == ids[:-1]):
            # Two parts cover the same runs (e.g. a chunk finished twice); rows are identical
            # by determinism, keep one.
            keep = np.concatenate([[True], ids[1:] != ids[:-1]])
            cols = {k: v[keep] for k, v in cols.items()}
        return cols

    def write(self, cols: Columns) -> None:
        """Writes a part, then its record (both atomically)."""
        first = int(cols["run_id"][0])
        table = self.pa.table({k: cols[k] for k in _order(cols)})
        table = table.replace_schema_metadata({"oism.sweep": self.identity})
        sink = self.pa.BufferOutputStream()
        self.pq.write_table(table, sink)
        data = sink.getvalue().to_pybytes()
        part = self.path / f"part-{first:010d}.parquet"
        record = {
            "format": CHECKPOINT_FORMAT,
            "part": part.name,
            "bytes": len(data),
            "sha256": _sha256(data),
            "run_ids": [int(i) for i in cols["run_id"]],
            "sweep": self.identity,
            # For the reader (the identity hash above covers them).
            "seed": self.meta["seed"],
            "controller_sha256": self.meta["controller_sha256"],
        }
        self._atomic_write(part, data)
        self._atomic_write(self.record_of(part), json.dumps(record).encode())


# --------------------------------------------------------------------------------------------
# Results


@dataclass(frozen=True)
class WorstCase:
    """One of the worst runs for a metric: replay it with ``oism.replay(ctrl, res, run_id)``.

    Attributes
    ----------
    run_id : int
    seed : int
        The run's own seed (from the sweep's seed and run_id).
    value : float
        The metric (NaN for a diverged run).
    diverged : bool

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3, q=1.0, mu=2.0)
    >>> res = oism.sweep(ctrl, n=8, seed=1, x0=oism.Ball(2.0), gamma=oism.RandomSines(1.0), T=0.5, progress=False)
    >>> w = res.summary().worst["worst_cost"][0]
    >>> 0 <= w.run_id < 8
    True
    """

    run_id: int
    seed: int
    value: float
    diverged: bool


@dataclass(frozen=True)
class SweepSummary:
    """Quantiles of the metrics and the worst runs (see :meth:`SweepResult.summary`).

    ``str(summary)`` is a table.

    Attributes
    ----------
    n, seed : int
        Runs and the sweep's seed.
    n_diverged : int
    diverged_run_ids : list of int
    probabilities : tuple of float
        The quantile levels.
    quantiles : dict
        ``quantiles[metric][p]``.
    worst : dict
        ``worst[metric]``: list of :class:`WorstCase`, the largest first.

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3, q=1.0, mu=2.0)
    >>> res = oism.sweep(ctrl, n=8, seed=1, x0=oism.Ball(2.0), gamma=oism.RandomSines(1.0), T=0.5, progress=False)
    >>> summ = res.summary(quantiles=(0.5, 1.0))
    >>> summ.n, summ.n_diverged, sorted(summ.quantiles)[:3]
    (8, 0, ['cost_0', 'cost_1', 'cost_2'])
    """

    n: int
    seed: int
    n_diverged: int
    diverged_run_ids: list[int]
    probabilities: tuple[float, ...]
    #: ``quantiles[metric][p]`` over the finite values (metric: max_abs_s, settled_error, worst_cost, cost_i).
    quantiles: dict[str, dict[float, float]]
    #: ``worst[metric]``: the largest values first (NaN first of all, as the worst).
    worst: dict[str, list[WorstCase]]

    def to_frame(self) -> Any:
        """The quantiles as a pandas DataFrame (rows: metrics, columns: probabilities).

        Returns
        -------
        pandas.DataFrame
            Needs pandas (``pip install '.[pandas]'``).
        """
        pd = importlib.import_module("pandas")
        return pd.DataFrame({p: {m: q[p] for m, q in self.quantiles.items()} for p in self.probabilities})

    def __str__(self) -> str:
        labels = [_plabel(p) for p in self.probabilities]
        width = max(len(m) for m in self.quantiles) if self.quantiles else 6
        lines = [
            f"oism sweep: {self.n} runs, seed {self.seed}, {self.n_diverged} diverged"
            + (f" (run_ids {_short(self.diverged_run_ids)})" if self.n_diverged else ""),
            " " * width + "".join(f"{lab:>12}" for lab in labels),
        ]
        for m, q in self.quantiles.items():
            lines.append(f"{m:<{width}}" + "".join(f"{q[p]:>12.4g}" for p in self.probabilities))
        lines.append("worst runs (replay with oism.replay(ctrl, res, run_id)):")
        for m, cases in self.worst.items():
            shown = ", ".join(f"run {c.run_id} ({c.value:.4g}{', diverged' if c.diverged else ''})" for c in cases)
            lines.append(f"  {m}: {shown}")
        return "\n".join(lines)

    def _repr_pretty_(self, p: Any, cycle: bool) -> None:  # IPython
        p.text(str(self))


def _plabel(p: float) -> str:
    if p == 0.0:
        return "min"
    if p == 1.0:
        return "max"
    return f"{100 * p:g}%"


def _short(ids: Sequence[int], k: int = 8) -> str:
    s = ", ".join(str(i) for i in ids[:k])
    return s + (", ..." if len(ids) > k else "")


@dataclass(eq=False)
class SweepResult:
    """The outcome of :func:`sweep`: one row of metrics per run, sorted by ``run_id``.

    Attributes
    ----------
    columns : dict of ndarray
        run_id, seed, max_abs_s, settled_error, cost_0 .. cost_{N-1}, worst_cost, diverged.
    n, seed : int
        Runs and the sweep's seed.
    x0 : Ball
    gamma : RandomSines
    T, settle_time : float or None
        As passed to :func:`sweep`.
    controller_hash : str
        SHA-256 of the controller's JSON (replays check it).
    backend : str
    checkpoint : str or None
    elapsed : float
        Wall time of the call, s.
    computed : int
        Runs computed by the call (the others came from the checkpoint).

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3, q=1.0, mu=2.0)
    >>> res = oism.sweep(ctrl, n=8, seed=1, x0=oism.Ball(2.0), gamma=oism.RandomSines(1.0), T=0.5, progress=False)
    >>> len(res), res.N, bool(res.columns["diverged"].any())
    (8, 3, False)
    """

    #: The columns: run_id (int64), seed (uint64), max_abs_s, settled_error, cost_0 ..
    #: cost_{N-1}, worst_cost (float64), diverged (bool).
    columns: Columns
    n: int
    seed: int
    x0: Ball
    gamma: RandomSines
    T: Optional[float]
    settle_time: Optional[float]
    controller_hash: str
    backend: str = "local"
    checkpoint: Optional[str] = None
    #: Wall time of this call (s) and runs it computed (the others came from the checkpoint).
    elapsed: float = 0.0
    computed: int = 0
    _frame: Any = field(default=None, repr=False, compare=False)

    @property
    def metrics(self) -> Any:
        """A pandas DataFrame (one row per run) if pandas is installed, else the dict of numpy
        arrays :attr:`columns`."""
        if self._frame is None:
            try:
                pd = importlib.import_module("pandas")
            except ImportError:
                return self.columns
            self._frame = pd.DataFrame({k: self.columns[k] for k in _order(self.columns)})
        return self._frame

    @property
    def N(self) -> int:
        """Number of plants (cost columns)."""
        return len(_cost_keys(self.columns))

    def __len__(self) -> int:
        return int(self.columns["run_id"].size)

    def spec(self) -> dict[str, Any]:
        """The keyword arguments of ``oism._oism.sweep_runs`` / ``replay_run`` for this sweep.

        Returns
        -------
        dict
        """
        return _spec_kwargs(self.seed, self.x0, self.gamma, self.T, self.settle_time)

    def summary(
        self, quantiles: Sequence[float] = (0.0, 0.5, 0.9, 0.99, 1.0), worst: int = 5
    ) -> SweepSummary:
        """Quantiles of max_abs_s, settled_error, worst_cost and each cost_i (over their finite
        values), the ``worst`` largest runs of max_abs_s, settled_error and worst_cost, and the diverged runs (by
        run_id and seed, to replay).

        Parameters
        ----------
        quantiles : sequence of float, default (0, 0.5, 0.9, 0.99, 1)
            Levels in [0, 1].
        worst : int, default 5
            How many of the worst runs per metric.

        Returns
        -------
        SweepSummary

        Raises
        ------
        InvalidValueError
            If a level is outside [0, 1] or worst < 0.
        """
        probs = tuple(float(p) for p in quantiles)
        if any(not (0.0 <= p <= 1.0) for p in probs):
            raise InvalidValueError(f"quantiles must lie in [0, 1], got {probs}", name="quantiles")
        worst = _integer(worst, "worst", "summary")
        if worst < 0:
            raise InvalidValueError(f"summary: worst must be >= 0, got {worst}", name="worst")
        c = self.columns
        ids, seeds, div = c["run_id"], c["seed"], c["diverged"]
        qs: dict[str, dict[float, float]] = {}
        for m in [*_METRICS, *_cost_keys(c)]:
            v = c[m]
            finite = v[np.isfinite(v)]
            if finite.size:
                vals = np.quantile(finite, probs) if probs else np.zeros(0)
            else:
                vals = np.full(len(probs), np.nan)
            qs[m] = {p: float(x) for p, x in zip(probs, vals)}
        worst_cases: dict[str, list[WorstCase]] = {}
        for m in _METRICS:
            v = c[m]
            key = np.where(np.isnan(v), np.inf, v)
            # Largest first; ties by run_id (stable sort on the reversed key).
            order = np.argsort(-key, kind="stable")[:worst]
            worst_cases[m] = [
                WorstCase(int(ids[i]), int(seeds[i]), float(v[i]), bool(div[i])) for i in order
            ]
        dids = [int(i) for i in ids[div]]
        return SweepSummary(
            n=len(self),
            seed=self.seed,
            n_diverged=len(dids),
            diverged_run_ids=dids,
            probabilities=probs,
            quantiles=qs,
            worst=worst_cases,
        )

    def plot(self, bins: int = 50, log: bool = False, fig: Any = None) -> Any:
        """Histograms of the settled estimation error and of the worst-case cost (matplotlib),
        with the median and the 99 % quantile marked. Returns the Figure.

        Parameters
        ----------
        bins : int, default 50
        log : bool, default False
            Logarithmic x axes (when every value is > 0).
        fig : matplotlib.figure.Figure, optional
            Draw into it (default: a new one).

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        ValueError
            If bins < 1 (from matplotlib).
        """
        import matplotlib.pyplot as plt

        if fig is None:
            fig = plt.figure(figsize=(10, 4))
        axes = fig.subplots(1, 2)
        panels = [
            ("settled_error", "settled estimation error max|x - x̂|"),
            ("worst_cost", "worst-case cost max_a h_a"),
        ]
        for ax, (m, title) in zip(axes, panels):
            v = self.columns[m]
            v = v[np.isfinite(v)]
            if log and v.size and np.all(v > 0):
                edges: Any = np.geomspace(v.min(), v.max(), bins + 1) if v.min() < v.max() else bins
                ax.set_xscale("log")
            else:
                edges = bins
            ax.hist(v, bins=edges, color="C0", alpha=0.8)
            if v.size:
                for p, style in ((0.5, "--"), (0.99, ":")):
                    x = float(np.quantile(v, p))
                    ax.axvline(x, color="k", linestyle=style, label=f"{_plabel(p)} = {x:.3g}")
                ax.legend(fontsize="small")
            ax.set_title(title)
            ax.set_xlabel(m)
            ax.set_ylabel("runs")
        n_div = int(np.count_nonzero(self.columns["diverged"]))
        fig.suptitle(f"{len(self)} runs, seed {self.seed}" + (f", {n_div} diverged" if n_div else ""))
        fig.tight_layout()
        return fig

    def replay(self, ctrl: _oism.Controller, run_id: int, *, record_every: int = 1) -> _oism.Trajectory:
        """Same as :func:`replay`: ``oism.replay(ctrl, self, run_id)``.

        Parameters
        ----------
        ctrl : Controller
            The controller of the sweep.
        run_id : int
        record_every : int, default 1

        Returns
        -------
        Trajectory

        Raises
        ------
        InvalidValueError
            As :func:`replay`.
        """
        return replay(ctrl, self, run_id, record_every=record_every)

    def __repr__(self) -> str:
        n_div = int(np.count_nonzero(self.columns["diverged"]))
        return (
            f"SweepResult(n={self.n}, seed={self.seed}, x0={self.x0}, gamma={self.gamma}, "
            f"T={self.T}, N={self.N}, diverged={n_div}, backend={self.backend!r})"
        )


# --------------------------------------------------------------------------------------------
# sweep / replay


def _optional_positive(value: Any, name: str, allow_zero: bool = False) -> Optional[float]:
    if value is None:
        return None
    v = _real(value, name, "sweep")
    if not (math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)):
        raise InvalidValueError(
            f"sweep: {name} must be finite and {'>=' if allow_zero else '>'} 0, got {v}", name=name
        )
    return v


def _chunks(ids: npt.NDArray[np.int64], size: int) -> list[npt.NDArray[np.int64]]:
    return [ids[i : i + size] for i in range(0, ids.size, size)]


def _default_chunk(n: int, threads: int) -> int:
    # Enough runs per call to keep every thread busy, at most MAX_CHUNK (progress and
    # checkpoint granularity), and about 10 chunks for medium sweeps.
    return max(1, min(MAX_CHUNK, n, max(4 * threads, -(-n // 10))))


def _progress_bar(enabled: bool, total: int, initial: int, chunks: int) -> Any:
    if not enabled or chunks < 2:
        return None
    try:
        tqdm = importlib.import_module("tqdm.auto").tqdm
    except ImportError:
        return None
    return tqdm(total=total, initial=initial, unit="run", desc="oism sweep", smoothing=0.1)


def _local_results(
    ctrl: Any, chunks: list[npt.NDArray[np.int64]], spec: Mapping[str, Any]
) -> Iterator[Columns]:
    for ids in chunks:
        yield run_chunk(ctrl, ids.tolist(), spec)


def _dask_results(
    ctrl: Any, chunks: list[npt.NDArray[np.int64]], spec: Mapping[str, Any], client: Any
) -> Iterator[Columns]:
    distributed = importlib.import_module("distributed")
    # The controller goes once to every worker (pickled: JSON through __reduce__).
    [ctrl_future] = client.scatter([ctrl], broadcast=True, hash=False)
    futures = [
        client.submit(run_chunk, ctrl_future, ids.tolist(), dict(spec), pure=False) for ids in chunks
    ]
    try:
        for fut in distributed.as_completed(futures):
            yield fut.result()
    finally:
        # On error, interruption or early close: do not leave work queued on the cluster.
        client.cancel(futures + [ctrl_future])


def _dask_client(client: Any) -> Any:
    try:
        distributed = importlib.import_module("distributed")
    except ImportError as e:
        raise ImportError(
            "backend='dask' needs dask.distributed: pip install '.[dask]' in a clone of the repository"
        ) from e
    if client is not None:
        return client
    try:
        return distributed.get_client()
    except ValueError:
        raise InvalidValueError(
            "backend='dask' needs a dask.distributed Client: pass client=..., or create one first",
            name="client",
        ) from None


def sweep(
    ctrl: _oism.Controller,
    n: int,
    seed: int = 0,
    *,
    x0: Ball,
    gamma: RandomSines,
    T: Optional[float] = None,
    settle_time: Optional[float] = None,
    backend: str = "local",
    client: Any = None,
    checkpoint: Union[str, os.PathLike[str], None] = None,
    progress: bool = True,
    chunk_size: Optional[int] = None,
) -> SweepResult:
    """Run ``n`` closed-loop simulations of ``ctrl`` (an :class:`oism.Controller`) over random
    scenarios and return their metrics.

    Run ``i`` (``run_id`` ``0 ≤ i < n``) starts from ``x(0)`` drawn by ``x0`` (:class:`Ball`)
    under a matched uncertainty drawn by ``gamma`` (:class:`RandomSines`), from a seed that
    depends only on ``(seed, i)``: results are identical whatever the number of threads, the
    ``chunk_size``, the backend, or a resumption from a checkpoint.

    ``T`` overrides the controller's horizon; ``settle_time`` is where the settled window of the
    estimation error starts (default half the horizon). ``backend`` is ``"local"`` (rayon over
    the local cores) or ``"dask"`` (``client``, a ``dask.distributed.Client``, default the
    current one). ``checkpoint``: a directory to store finished chunks in and resume from (see
    the module's doc: parts are checksummed and checked on resume, a bad one is recomputed with
    an :class:`oism.CheckpointWarning`; one writer at a time, a second one is refused).
    ``n`` is at most :data:`MAX_RUNS`. ``progress``: a tqdm bar if tqdm is installed and there is more than one
    chunk. ``chunk_size``: runs per Rust call / Dask task (default: at most 256).

    Parameters
    ----------
    ctrl : Controller
    n : int
        Number of runs, ≥ 1.
    seed : int, default 0
        In [0, 2**64).
    x0 : Ball
        The distribution of x(0).
    gamma : RandomSines
        The distribution of γ.
    T, settle_time : float, optional
    backend : {"local", "dask"}, default "local"
    client : dask.distributed.Client, optional
        With ``backend="dask"`` (``pip install '.[dask]'``).
    checkpoint : str or os.PathLike, optional
        Directory of finished chunks (needs pyarrow, ``pip install '.[pandas]'``).
    progress : bool, default True
        A tqdm bar (``pip install '.[progress]'``).
    chunk_size : int, optional

    Returns
    -------
    SweepResult

    Raises
    ------
    InvalidValueError
        If an argument is out of range or of the wrong kind (``.name`` names it), or the
        checkpoint belongs to another sweep.
    ImportError
        If the backend or the checkpoint needs a package that is not installed.

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3, q=1.0, mu=2.0)
    >>> res = oism.sweep(ctrl, n=8, seed=1, x0=oism.Ball(2.0), gamma=oism.RandomSines(1.0), T=0.5, progress=False)
    >>> res
    SweepResult(n=8, seed=1, x0=Ball(mu=2.0), gamma=RandomSines(q=1.0, k=3, omega_min=0.2, omega_max=5.0), T=0.5, N=3, diverged=0, backend='local')
    """
    ctrl = _controller(ctrl, "sweep")
    n = _integer(n, "n", "sweep")
    if not (1 <= n <= MAX_RUNS):
        raise InvalidValueError(f"sweep: n must be in [1, {MAX_RUNS}] (MAX_RUNS), got {_shown(n)}", name="n")
    seed = _integer(seed, "seed", "sweep")
    if not (0 <= seed < 2**64):
        raise InvalidValueError(f"sweep: seed must be in [0, 2**64), got {seed}", name="seed")
    if not isinstance(x0, Ball):
        raise InvalidValueError(f"sweep: x0 must be an oism.Ball, got {x0!r}", name="x0")
    if not isinstance(gamma, RandomSines):
        raise InvalidValueError(f"sweep: gamma must be an oism.RandomSines, got {gamma!r}", name="gamma")
    T = _optional_positive(T, "T")
    settle_time = _optional_positive(settle_time, "settle_time", allow_zero=True)
    progress = _flag(progress, "progress", "sweep")
    if not isinstance(backend, str) or backend not in ("local", "dask"):
        raise InvalidValueError(f"sweep: backend must be 'local' or 'dask', got {backend!r}", name="backend")
    if backend == "local" and client is not None:
        raise InvalidValueError("sweep: client is only used with backend='dask'", name="client")
    if chunk_size is not None:
        chunk_size = _integer(chunk_size, "chunk_size", "sweep")
        if chunk_size < 1:
            raise InvalidValueError(f"sweep: chunk_size must be >= 1, got {chunk_size}", name="chunk_size")

    start = time.perf_counter()
    spec = _spec_kwargs(seed, x0, gamma, T, settle_time)
    chash = _controller_hash(ctrl)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "n": n,
        "seed": seed,
        "mu": x0.mu,
        "q": gamma.q,
        "k": gamma.k,
        "omega_min": gamma.omega_min,
        "omega_max": gamma.omega_max,
        "T": T,
        "settle_time": settle_time,
        "controller_sha256": chash,
        "oism_version": getattr(_oism, "__version__", "?"),
    }

    ckpt = _Checkpoint(checkpoint, meta, ctrl.N) if checkpoint is not None else None
    try:
        return _sweep(ctrl, n, seed, x0, gamma, T, settle_time, backend, client, ckpt, progress,
                      chunk_size, spec, chash, start)
    finally:
        if ckpt is not None:
            ckpt.close()


def _sweep(
    ctrl: _oism.Controller, n: int, seed: int, x0: Ball, gamma: RandomSines, T: Optional[float],
    settle_time: Optional[float], backend: str, client: Any, ckpt: Optional[_Checkpoint],
    progress: bool, chunk_size: Optional[int], spec: Mapping[str, Any], chash: str, start: float,
) -> SweepResult:
    parts: list[Columns] = []
    done = _empty_ids()
    if ckpt is not None:
        prev = ckpt.read(n)
        if prev is not None:
            parts.append(prev)
            done = prev["run_id"]
    missing = np.setdiff1d(np.arange(n, dtype=np.int64), done, assume_unique=True)

    if backend == "dask" and missing.size:
        client = _dask_client(client)
        threads = max(1, sum(client.nthreads().values()))
        size = chunk_size or max(1, min(MAX_CHUNK, -(-int(missing.size) // (4 * threads))))
    else:
        size = chunk_size or _default_chunk(int(missing.size) or 1, os.cpu_count() or 1)
    chunks = _chunks(missing, size)

    bar = _progress_bar(progress, n, int(done.size), len(chunks))
    results: Iterable[Columns]
    if not chunks:
        results = ()
    elif backend == "dask":
        results = _dask_results(ctrl, chunks, spec, client)
    else:
        results = _local_results(ctrl, chunks, spec)
    try:
        for cols in results:
            cols = _normalise(cols)
            if ckpt is not None:
                ckpt.write(cols)
            parts.append(cols)
            if bar is not None:
                bar.update(int(cols["run_id"].size))
    finally:
        if bar is not None:
            bar.close()
        close = getattr(results, "close", None)
        if close is not None:
            close()

    columns = _concat(parts)
    if not np.array_equal(columns["run_id"], np.arange(n)):  # pragma: no cover - internal check
        raise RuntimeError("oism.sweep: the runs do not cover 0..n-1 exactly once")
    return SweepResult(
        columns=columns,
        n=n,
        seed=seed,
        x0=x0,
        gamma=gamma,
        T=T,
        settle_time=settle_time,
        controller_hash=chash,
        backend=backend,
        checkpoint=None if ckpt is None else str(ckpt.path),
        elapsed=time.perf_counter() - start,
        computed=int(missing.size),
    )


def replay(
    ctrl: _oism.Controller, res: SweepResult, run_id: int, *, record_every: int = 1
) -> _oism.Trajectory:
    """The full trajectory (an ``oism.Trajectory``) of run ``run_id`` of the sweep ``res``,
    recorded every ``record_every`` samples: the same scenario and the same numbers as the
    sweep's row. ``ctrl`` must be the controller of the sweep.

    Parameters
    ----------
    ctrl : Controller
        The controller of the sweep (checked by the hash of its JSON).
    res : SweepResult
    run_id : int
        In [0, res.n).
    record_every : int, default 1

    Returns
    -------
    Trajectory

    Raises
    ------
    TypeError
        If ctrl is not an oism.Controller.
    InvalidValueError
        If res is not a SweepResult, run_id or record_every is out of range, or ctrl is
        another controller.

    Examples
    --------
    >>> ex = oism.examples.paper()
    >>> ctrl = oism.Controller(oism.minmax_lq(ex.system, ex.x0, ex.T), dt=1e-3, q=1.0, mu=2.0)
    >>> res = oism.sweep(ctrl, n=8, seed=1, x0=oism.Ball(2.0), gamma=oism.RandomSines(1.0), T=0.5, progress=False)
    >>> traj = oism.replay(ctrl, res, 3)
    >>> bool(traj.summary()["worst_cost"] == res.columns["worst_cost"][3])
    True
    """
    ctrl = _controller(ctrl, "replay")
    if not isinstance(res, SweepResult):
        raise InvalidValueError(f"replay: res must be a SweepResult, got {type(res).__name__}", name="res")
    run_id = _integer(run_id, "run_id", "replay")
    if not (0 <= run_id < res.n):
        raise InvalidValueError(f"replay: run_id must be in [0, {res.n}), got {run_id}", name="run_id")
    record_every = _integer(record_every, "record_every", "replay")
    if record_every < 1:
        raise InvalidValueError(f"replay: record_every must be >= 1, got {record_every}", name="record_every")
    if _controller_hash(ctrl) != res.controller_hash:
        raise InvalidValueError(
            "replay: ctrl is not the controller this sweep ran (its JSON differs)", name="ctrl"
        )
    return _oism.replay_run(ctrl, run_id, record_every=record_every, **res.spec())
