"""The one path through which the project opens, reads and writes files.

Reading: every failure of the operating system (no permission, a symlink loop, a folder where a
file should be, an I/O error) and every file larger than its kind may be becomes one
`DataFormatError` naming the file, so no loader ever shows an ``OSError`` traceback. Writing:
`write_atomic` writes a temporary sibling and renames it over the target, so a process killed
mid-write leaves either the old file or the new one, never a truncated prefix. The marker of
`cowin generate` (`write_marker`, `require_finished`) says whether a generated folder is whole.
"""

import contextlib
import glob
import json
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from cowin.errors import DataFormatError

MIB = 1 << 20
# What a file of each kind may hold: far above any genuine file (a KITTI scan is ~2 MB, a label
# or calibration file a few KB, a config a few KB), far below what would exhaust memory.
MAX_TEXT_BYTES = 64 * MIB
MAX_CONFIG_BYTES = 1 * MIB
MAX_BINARY_BYTES = 1024 * MIB

GENERATE_MARKER = "cowin-generate.json"  # written first (unfinished) and last (finished)


def relative_inside(path: str | Path, root: str | Path) -> str:
    """``path`` relative to ``root`` where it lies inside it, else as given: a path written into a
    JSON record reads the same on every checkout of the repository."""
    resolved, base = Path(path).resolve(), Path(root).resolve()
    return str(resolved.relative_to(base) if resolved.is_relative_to(base) else path)


def _reason(err: OSError) -> str:
    """One line from an OSError (its strerror, else its class name)."""
    return (err.strerror or type(err).__name__).splitlines()[0]


def check_file(path: str | Path, what: str, max_bytes: int = MAX_BINARY_BYTES) -> int:
    """The size of a readable regular file; anything else is a `DataFormatError` naming it."""
    path = Path(path)
    try:
        info = path.stat()  # follows symlinks: a loop or a dangling link fails here
    except FileNotFoundError:
        raise DataFormatError(path, f"{what} not found") from None
    except OSError as err:
        raise DataFormatError(path, f"cannot read the {what}: {_reason(err)}") from None
    if not stat.S_ISREG(info.st_mode):
        raise DataFormatError(path, f"the {what} is not a regular file")
    if info.st_size > max_bytes:
        raise DataFormatError(
            path, f"{info.st_size} bytes, more than the {max_bytes} bytes a {what} may hold"
        )
    return info.st_size


def exists(path: str | Path) -> bool:
    """Whether anything is at ``path``, a broken or looping symlink included.

    ``Path.exists`` says False for a symlink loop, which would let a damaged prediction file
    pass for a missing one ("no detections").
    """
    return os.path.lexists(path)


@contextlib.contextmanager
def open_file(path: str | Path, what: str, max_bytes: int = MAX_BINARY_BYTES) -> Iterator[BinaryIO]:
    """``open(path, "rb")`` after `check_file`; an OSError while reading names the file too."""
    path = Path(path)
    check_file(path, what, max_bytes)
    try:
        with path.open("rb") as handle:
            yield handle
    except OSError as err:
        raise DataFormatError(path, f"cannot read the {what}: {_reason(err)}") from None


def read_bytes(path: str | Path, what: str, max_bytes: int = MAX_BINARY_BYTES) -> bytes:
    """The whole file, or a one-line `DataFormatError`."""
    with open_file(path, what, max_bytes) as handle:
        return handle.read()


def read_text(path: str | Path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The file as UTF-8 text; bytes that are not UTF-8 become U+FFFD (the parsers reject them)."""
    return read_bytes(path, what, max_bytes).decode("utf-8", errors="replace")


def new_file_mode() -> int:
    """The mode ``open`` gives a new file under this process's umask (``0o666 & ~umask``)."""
    umask = os.umask(0o022)  # read by setting: os offers no getter; restored on the next line
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_open(path: str | Path, *, durable: bool = False) -> Iterator[BinaryIO]:
    """A binary stream to a temporary sibling of ``path``, renamed over it when the block ends.

    A rename within one folder is atomic on POSIX, so a reader (or a process killed mid-write)
    never sees a prefix of the file; on an exception the temporary file goes and ``path`` stays
    as it was. The file gets the usual mode of a new file (`new_file_mode`), not ``mkstemp``'s
    0600. ``durable`` (checkpoints) also fsyncs the file and its folder and first removes the
    temporary files a killed writer of ``path`` left; without it this guards against killed
    processes only (a per-file fsync, or a folder listing per file, would slow ``cowin generate``
    many times over).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{glob.escape(path.name)}.*.tmp") if durable else ():
        stale.unlink(missing_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as stream:
            yield stream
            if durable:
                stream.flush()
                os.fsync(stream.fileno())
        os.chmod(temporary, new_file_mode())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    if durable:
        _fsync_folder(path.parent)


def _fsync_folder(folder: Path) -> None:
    """Make a rename itself durable (POSIX); harmless where folders cannot be opened."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def write_atomic(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` through `atomic_open`: ``path`` holds the old bytes or the new, no part."""
    with atomic_open(path) as stream:
        stream.write(data.encode("utf-8") if isinstance(data, str) else data)


def write_marker(root: str | Path, *, finished: bool, **details: object) -> None:
    """The ``cowin generate`` marker: ``finished=False`` first, ``finished=True`` last."""
    text = json.dumps({"finished": finished, **details}, sort_keys=True) + "\n"
    write_atomic(Path(root) / GENERATE_MARKER, text)


def require_finished(root: str | Path) -> None:
    """Refuse a folder whose ``cowin generate`` run never finished (its marker says so).

    Real datasets carry no marker and pass; a generated folder is whole only once its marker
    says ``finished`` (written after every other file).
    """
    marker = Path(root) / GENERATE_MARKER
    if not exists(marker):
        return
    try:
        finished = json.loads(read_text(marker, "generate marker", MIB)).get("finished") is True
    except (ValueError, AttributeError):
        finished = False
    if not finished:
        raise DataFormatError(
            marker,
            "this folder is the output of a `cowin generate` run that did not finish; "
            "generate it again with --overwrite",
        )
