"""Writing result files so that none is ever half-written, and reading the files of a folder that may
come from someone else (a FIFO, a device or a huge file where a result file belongs)."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import pathlib
import socket
import stat
import sys
import time

# The biggest JSON file read from a folder: sweep.json, the biggest, holds about 4 kB per configuration
# (0.13 MB for the committed 39 configurations x 30 runs); a bigger one was not written by snn-arm.
MAX_JSON_BYTES = 32 * 2**20
_KINDS = {stat.S_IFDIR: "a folder", stat.S_IFIFO: "a FIFO", stat.S_IFCHR: "a device", stat.S_IFBLK: "a device",
          stat.S_IFSOCK: "a socket", stat.S_IFLNK: "a symlink"}
TMP_SUFFIX = ".tmp"


def _kind(mode: int) -> str:
    return _KINDS.get(stat.S_IFMT(mode), "a special file")


def atomic_write(path: pathlib.Path, write) -> None:
    """Writes through a temporary file and renames it, so no file is ever half-written. On any failure
    the temporary file is removed, and an OSError (a full disk) names ``path``."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}{TMP_SUFFIX}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.unlink(missing_ok=True)  # left by a killed process of this pid, or planted (a symlink is not followed)
        with open(tmp, "xb") as f:  # created anew: never written through a symlink
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as error:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(error, OSError):  # of its kind (FileExistsError, ...), naming the file
            raise type(error)(f"cannot write {path}: {error.strerror or error}") from None
        raise


def remove_leftovers(folder: pathlib.Path) -> None:
    """Removes the temporary files that killed writers left in ``folder`` (never a finished file: that
    is renamed into place); called by the invocation holding the folder's lock, the one writer there."""
    for path in pathlib.Path(folder).glob(f".*{TMP_SUFFIX}"):
        if path.is_symlink() or not path.is_dir():
            path.unlink(missing_ok=True)


def write_json(path: pathlib.Path, data, indent=None) -> None:
    atomic_write(path, lambda f: f.write(json.dumps(data, indent=indent).encode()))


def open_regular(path: pathlib.Path, max_bytes: int):
    """``path`` open for reading (binary) if it is a regular file of at most ``max_bytes``, else ValueError
    saying what it is. Never waits: a FIFO is opened without blocking and refused, as is a device
    (/dev/zero never ends)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{_kind(info.st_mode)}, not a regular file")
        if info.st_size > max_bytes:
            raise ValueError(f"{info.st_size / 2**20:.1f} MiB, more than the {max_bytes / 2**20:.1f} MiB such a "
                             "file holds")
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: pathlib.Path, what: str = "file") -> bytes:
    """What a received text file (JSON, a spec or sweep's TOML) holds; ValueError naming it when it is no
    regular file of at most MAX_JSON_BYTES (a FIFO or a device would hang or never end)."""
    path = pathlib.Path(path)
    try:
        with open_regular(path, MAX_JSON_BYTES) as f:
            return f.read()
    except ValueError as error:
        raise ValueError(f"{path} is not a readable {what} ({error})") from None


def read_json(path: pathlib.Path, what: str = "file"):
    """The JSON in ``path``; a damaged file, or one that is no regular file of at most MAX_JSON_BYTES,
    gives a ValueError naming it."""
    path = pathlib.Path(path)
    text = read_bytes(path, what)
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as error:  # RecursionError: nested too deep
        raise ValueError(f"{path} is not a readable {what} (damaged JSON: {error})") from None


class FolderBusy(ValueError):
    """Another process holds a folder's lock."""


def open_lock(path: pathlib.Path):
    """The lock file at ``path`` open for reading and writing (made if missing); ValueError when it is no
    plain file of its own: its text is overwritten, so a symlink or hard link planted in a received folder
    would overwrite the file it leads to."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as error:
        if error.errno not in (errno.ELOOP, errno.EISDIR):
            raise
        why = _kind(os.lstat(path).st_mode)
    else:
        info = os.fstat(fd)
        if stat.S_ISREG(info.st_mode) and info.st_nlink == 1:
            return os.fdopen(fd, "r+")
        os.close(fd)
        why = "a hard link" if stat.S_ISREG(info.st_mode) else _kind(info.st_mode)
    raise ValueError(f"{path} is {why}: a folder's lock file must be a plain file of its own (every invocation "
                     "rewrites it); remove it")


class FolderLock:
    """An exclusive lock on a results folder for a whole invocation (``DIR/.lock``).

    ``flock`` is released by the kernel when its holder dies, however it dies, so a lock file
    left by a killed process is simply taken over; the file names the holder for the message.
    """

    NAME = ".lock"

    def __init__(self, folder):
        self.folder = pathlib.Path(folder)
        self._file = None

    def __enter__(self):
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / self.NAME
        f = open_lock(path)
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.seek(0)
            holder = " ".join(f.read().split()) or "another process"
            f.close()
            raise FolderBusy(f"{self.folder} is in use by {holder}; wait for it to finish or choose another "
                             "--out") from None
        f.seek(0)
        f.truncate()
        started = time.strftime("%Y-%m-%d %H:%M:%S")
        f.write(f"pid {os.getpid()} on {socket.gethostname()} since {started}: {' '.join(sys.argv)[:200]}\n")
        f.flush()
        self._file = f
        remove_leftovers(self.folder)
        return self

    def __exit__(self, *exc):
        self._file.close()  # closing releases the flock
        self._file = None


def set_aside(path: pathlib.Path, why: str) -> pathlib.Path:
    """Renames a damaged file out of the way (never deletes it) and says so in one line."""
    aside = path.with_name(f"{path.name}.damaged-{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}")
    os.replace(path, aside)
    print(f"set aside damaged {path} ({why}) as {aside.name}; it is recomputed", file=sys.stderr)
    return aside


def check_inside(folder: pathlib.Path, path: pathlib.Path) -> pathlib.Path:
    """``path`` if it resolves inside ``folder`` (no symlink leads out), else ValueError."""
    root, target = pathlib.Path(folder).resolve(), pathlib.Path(path).resolve()
    if target != root and root not in target.parents:
        raise ValueError(f"{path} leads outside {folder} (to {target}); refusing to write results there")
    return pathlib.Path(path)


def check_writable(path: pathlib.Path) -> pathlib.Path:
    """``path`` if a file can be written there (its folder is made), else OSError naming it: checked
    before long work whose output would otherwise be lost."""
    path = pathlib.Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.with_name(f".{path.name}.{os.getpid()}.probe")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as error:
        raise OSError(f"cannot write {path}: {error.strerror or error}") from None
    return path
