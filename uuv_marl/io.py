"""Safe artifacts: atomic writes with ordinary permissions, strict JSON, early path checks.

Atomic writes: the data goes to a temporary file in the destination folder, is flushed and
fsynced, and then replaces the destination with ``os.replace`` (atomic on POSIX and Windows).
The temporary file is created by ``tempfile.mkstemp``, which makes it mode 0600; before the
replace it gets the mode an ordinary ``open()`` would give (``0666 & ~umask``, 0644 under the
usual umask 022) or, when the destination already exists, the destination's own mode, so
results, figures and checkpoints can be shared exactly as if they had been written directly.

Strict JSON: :func:`strict_json` never writes ``NaN`` / ``Infinity`` (not JSON; many parsers
reject them); a non-finite number becomes ``null`` and its dotted path is listed with its
meaning (``"inf"``, ``"-inf"``, ``"nan"``) under the top-level key ``"non_finite"``.

Reading: :func:`read_text_file` / :func:`read_json_file` turn an unreadable, non-UTF-8 or
non-JSON file into an ArtifactError naming it (the scripts' one line ``error: ...``).

Archives: :func:`check_archive` reads a zip's central directory and refuses, before anything
is decompressed, more than :data:`MAX_ARCHIVE_BYTES` uncompressed in all, a member over
:data:`MAX_ARCHIVE_MEMBER` or more than :data:`MAX_ARCHIVE_MEMBERS` members (a zip bomb);
:func:`load_npz` then reads each ``.npy`` member's header and refuses an array whose shape x
dtype size exceeds what the member holds, or any object dtype, before allocating it.

Path checks: :func:`check_output_file` / :func:`check_output_dir` let a script refuse an
unwritable ``--out`` / ``--json`` before it spends minutes on the work, naming the user's path.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import stat
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from uuv_marl.errors import ArtifactError, ConfigError


def _umask() -> int:
    """The process umask, read without changing it where the OS allows (Linux /proc)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    # elsewhere the only portable way is to set and restore it (a short, harmless window)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _target_mode(path: Path) -> int:
    """The permission bits ``path`` should get: its current ones, else 0666 & ~umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", encoding: str | None = "utf-8"
                ) -> Iterator[IO]:
    """Open a temporary file that atomically replaces ``path`` when the block exits cleanly.

    On an exception the temporary file is removed and ``path`` is left untouched. An OSError
    names ``path`` (the user's path), not the temporary file.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise OSError(err.errno, f"cannot write {path}: {err.strerror}") from err
    binary = "b" in mode
    try:
        with os.fdopen(fd, mode, encoding=None if binary else encoding) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _target_mode(path))
        try:
            os.replace(tmp, path)
        except OSError as err:  # e.g. path is a directory: say so with the user's path
            raise OSError(err.errno, f"cannot write {path}: {err.strerror}") from err
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as fh:
        fh.write(text)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_temp(path: str | Path, data: bytes) -> Path:
    """``data`` in a new temporary file beside ``path`` (``.NAME.*.tmp``): written, fsynced
    and given the mode ``path`` would get (as :func:`atomic_open` does), but not yet in
    place; ``os.replace(temp, path)`` puts it there atomically. For a writer that replaces
    several files in an order of its own (the checkpoints of :mod:`uuv_marl.agents.runs`).
    On an error the temporary file is removed; an OSError names ``path``."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise OSError(err.errno, f"cannot write {path}: {err.strerror}") from err
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.chmod(tmp, _target_mode(path))
    except BaseException as err:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(err, OSError):
            raise OSError(err.errno, f"cannot write {path}: {err.strerror}") from err
        raise
    return Path(tmp)


# ------------------------------------------------------------------------------- strict JSON
def nonfinite_token(x: float) -> str:
    """``"inf"``, ``"-inf"`` or ``"nan"``: how CSV files and the ``non_finite`` map spell it."""
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def finite_or_none(obj: Any, path: str = "", flags: dict[str, str] | None = None) -> Any:
    """A copy of ``obj`` (mappings, lists, numbers) with non-finite floats replaced by None.

    Each replaced value is recorded in ``flags`` as ``{dotted.path[i]: "inf" | "-inf" |
    "nan"}``. numpy scalars and arrays become plain Python numbers and lists.
    """
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy scalar / array
        obj = obj.tolist()
    if isinstance(obj, float):
        if math.isfinite(obj):
            return obj
        if flags is not None:
            flags[path or "."] = nonfinite_token(obj)
        return None
    if isinstance(obj, Mapping):
        return {str(k): finite_or_none(v, f"{path}.{k}" if path else str(k), flags)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v, f"{path}[{i}]", flags) for i, v in enumerate(obj)]
    return obj


def strict_json(obj: Mapping[str, Any], indent: int | None = 1) -> str:
    """Strict JSON text of a mapping: non-finite numbers are null, listed in ``non_finite``.

    ``json.loads`` with ``parse_constant`` left alone, JavaScript's ``JSON.parse`` and every
    other standard parser read the result; ``allow_nan=False`` guarantees it.
    """
    flags: dict[str, str] = {}
    clean = finite_or_none(obj, "", flags)
    if flags:
        clean["non_finite"] = flags
    return json.dumps(clean, indent=indent, allow_nan=False)


def from_strict_json(text: str) -> dict[str, Any]:
    """The mapping :func:`strict_json` wrote, its non-finite numbers restored from
    ``non_finite`` (which is dropped). Keys may contain dots (a model path): each dotted path
    is resolved against the keys that exist."""
    return restore_non_finite(json.loads(text))


def restore_non_finite(data: Any) -> Any:
    """``data`` (parsed strict JSON) with the numbers its ``non_finite`` map lists restored,
    and the map dropped (in place); KeyError, IndexError, TypeError or ValueError when the
    map names no value."""
    flags = data.pop("non_finite", {}) if isinstance(data, dict) else {}
    for path, token in flags.items():
        node, rest = data, path
        while True:
            if isinstance(node, list):
                close = rest.index("]")
                index, rest = int(rest[1:close]), rest[close + 1:].removeprefix(".")
                where: Any = index
            else:
                where = max((k for k in node if rest == k or rest.startswith((k + ".", k + "["))),
                            key=len)
                rest = rest[len(where):].removeprefix(".")
            if not rest:
                node[where] = float(token)
                break
            node = node[where]
    return data


def read_text_file(path: str | Path, what: str) -> str:
    """The UTF-8 text of ``path``; ArtifactError naming the file and ``what`` it should be
    when it cannot be read or is not UTF-8 (with the byte offset)."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise ArtifactError(str(path), f"<byte {err.start}: not UTF-8>", what) from None
    except OSError as err:
        raise ArtifactError(str(path), f"<unreadable: {err.strerror}>", what) from None


def read_json_file(path: str | Path, what: str) -> Any:
    """The JSON of ``path`` (strict JSON's ``non_finite`` restored, :func:`from_strict_json`;
    the NaN / Infinity of older files read too); ArtifactError naming the file and ``what``
    it should be when it does not read or parse."""
    text = read_text_file(path, what)
    try:
        data = json.loads(text)
    except ValueError as err:  # json.JSONDecodeError
        raise ArtifactError(str(path), f"<not JSON: {err}>", what) from None
    try:
        return restore_non_finite(data)
    except (KeyError, IndexError, TypeError, ValueError, AttributeError):
        raise ArtifactError(str(path), "<a non_finite map that names no value>", what) from None


def csv_value(x: Any) -> Any:
    """A CSV cell: a non-finite float spelled ``inf`` / ``-inf`` / ``nan`` (the tokens that
    ``float()``, numpy and pandas read back), anything else unchanged."""
    if isinstance(x, float) and not math.isfinite(x):
        return nonfinite_token(x)
    return x


# ------------------------------------------------------------------------------- path checks
def _nearest_existing(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.exists():
            return parent
    return Path(".")


def _write_problem(folder: Path) -> str | None:
    """Why nothing can be written in ``folder`` (None: a probe file was created and removed).

    A real write, not ``os.access``: root passes every permission test, and neither sees a
    read-only mount, a pseudo file system (``/proc``, ``/sys``) or a full quota.
    """
    if not folder.is_dir():
        return f"{folder} is not a directory"
    try:
        fd, probe = tempfile.mkstemp(prefix=".uuv_marl_probe.", dir=folder)
    except OSError as err:
        return f"{folder} is not writable ({err.strerror})"
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return None


def check_output_file(path: str | Path, option: str) -> Path:
    """Refuse, before any work, an output file that cannot be written (ConfigError naming
    ``option`` and the user's path): a directory, something that is not a regular file (a
    FIFO or a device: the atomic replace would swap it for a file), a read-only file, or a
    folder that cannot be created or written (tested by writing a probe file there). An
    existing regular file is fine (it is replaced)."""
    path = Path(path)
    require_msg = "a file path whose folder exists (or can be created) and is writable"
    if path.is_dir():
        raise ConfigError(option, str(path), f"{require_msg}; this is a directory")
    if path.exists() and not path.is_file():
        raise ConfigError(option, str(path), f"{require_msg}; this is not a regular file")
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(option, str(path), f"{require_msg}; this file is not writable")
    problem = _write_problem(_nearest_existing(path.parent))
    if problem:
        raise ConfigError(option, str(path), f"{require_msg}; {problem}")
    return path


def check_output_dir(path: str | Path, option: str) -> Path:
    """Refuse, before any work, an output folder that cannot be written (ConfigError naming
    ``option`` and the user's path): an existing file, or a place where a probe file cannot
    be written."""
    path = Path(path)
    require_msg = "a folder that exists (or can be created) and is writable"
    if path.exists() and not path.is_dir():
        raise ConfigError(option, str(path), f"{require_msg}; this is an existing file")
    problem = _write_problem(_nearest_existing(path))
    if problem:
        raise ConfigError(option, str(path), f"{require_msg}; {problem}")
    return path


# ------------------------------------------------------------------------------- archives
#: the most bytes every member of one zip / npz may inflate to together (a model of this
#: project is about 1 MB, a trainer-jax checkpoint a few MB)
MAX_ARCHIVE_BYTES = 512 * 2**20
#: the most bytes one member may inflate to
MAX_ARCHIVE_MEMBER = 256 * 2**20
#: the most members one archive may have
MAX_ARCHIVE_MEMBERS = 4096


def _archive_error(path: Path, value: Any, what: str, problem: str) -> ArtifactError:
    return ArtifactError(str(path), value, f"{what}; {problem}")


def check_archive(path: str | Path, what: str) -> list[zipfile.ZipInfo]:
    """The members of the zip ``path`` from its central directory (nothing is decompressed),
    ArtifactError naming the file when it is no zip (truncated), or inflates beyond the
    limits above (the sizes the directory declares bound what decompression may produce:
    ``zipfile`` stops at the declared size and checks the CRC)."""
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as archive:
            infos = archive.infolist()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as err:
        raise _archive_error(path, "<not an intact zip>", what,
                             f"{type(err).__name__}: {err} (truncated, or another kind of "
                             "file)") from None
    if len(infos) > MAX_ARCHIVE_MEMBERS:
        raise _archive_error(path, f"{len(infos)} members", what,
                             f"at most {MAX_ARCHIVE_MEMBERS} members")
    big = [i for i in infos if i.file_size > MAX_ARCHIVE_MEMBER]
    if big:
        raise _archive_error(path, f"member {big[0].filename}: {big[0].file_size} bytes", what,
                             f"members of at most {MAX_ARCHIVE_MEMBER} bytes uncompressed")
    total = sum(i.file_size for i in infos)
    if total > MAX_ARCHIVE_BYTES:
        raise _archive_error(path, f"{total} bytes uncompressed", what,
                             f"at most {MAX_ARCHIVE_BYTES} bytes uncompressed in all")
    return infos


def _npy_array(fh: IO[bytes], info: zipfile.ZipInfo) -> np.ndarray:
    """One ``.npy`` member: its header checked (no object dtype; shape x itemsize within
    the member's declared size) before the array is allocated and read."""
    version = np.lib.format.read_magic(fh)
    header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
              else np.lib.format.read_array_header_2_0)
    shape, fortran, dtype = header(fh)
    if dtype.hasobject:
        raise ValueError(f"{info.filename}: an object array (pickle), refused")
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if nbytes > info.file_size - fh.tell():
        raise ValueError(f"{info.filename}: a header of shape {shape} {dtype} "
                         f"({nbytes} bytes) in a member of {info.file_size} bytes")
    data = bytearray(fh.read(nbytes))  # writable, like np.load's arrays
    if len(data) != nbytes:
        raise ValueError(f"{info.filename}: {len(data)} of {nbytes} bytes")
    array = np.frombuffer(data, dtype=dtype)
    return array.reshape(shape[::-1]).transpose() if fortran else array.reshape(shape)


def load_npz(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` ``path`` ({name: array}), with
    :func:`check_archive`'s limits and each member's header checked before anything is
    allocated; nothing is unpickled. ArtifactError names the file (and member) otherwise."""
    path = Path(path)
    infos = check_archive(path, what)
    arrays: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for info in infos:
                if not info.filename.endswith(".npy"):
                    raise ValueError(f"{info.filename}: not an .npy member")
                with archive.open(info) as fh:
                    arrays[info.filename[:-4]] = _npy_array(fh, info)
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as err:
        raise _archive_error(path, "<unreadable>", what,
                             f"{type(err).__name__}: {err}") from None
    return arrays
