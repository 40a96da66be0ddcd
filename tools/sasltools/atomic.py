"""Atomic file writes: the data goes to a temporary file beside the target, is flushed to disk
(fsync), and replaces the target in one step (os.replace), so a reader sees the old file or the
whole new one, never a part. On an error the temporary file is removed and the target is left as
it was."""
import contextlib
import os


def temporary_name(path, suffix=""):
    """The temporary file beside path: hidden, named after it and this process, ending in suffix
    (a writer that picks the format by extension needs the target's)."""
    folder, base = os.path.split(os.path.abspath(path))
    return os.path.join(folder, f".{base}.part-{os.getpid()}{suffix}")


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder):
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems cannot sync a folder
    finally:
        os.close(fd)


def commit(tmp, path):
    """Moves a complete temporary file onto path: synced to disk first, then renamed in one step."""
    _fsync(tmp)
    os.replace(tmp, path)
    _fsync_folder(os.path.dirname(os.path.abspath(path)))


@contextlib.contextmanager
def atomic_path(path, suffix="", mode=None):
    """Yields a temporary path to write the whole file to (by any means: open, cv2.imwrite, zipfile,
    gzip); on leaving the block without an error it is synced and moved onto path (with mode, where
    given, as its permission bits)."""
    tmp = temporary_name(path, suffix)
    try:
        yield tmp
        if mode is not None:
            os.chmod(tmp, mode)
        commit(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


@contextlib.contextmanager
def atomic_open(path, mode="w", suffix="", newline=None, encoding=None, permissions=None):
    """open() on a temporary file that replaces path when the block ends without an error."""
    with atomic_path(path, suffix, permissions) as tmp:
        kwargs = {} if "b" in mode else {"newline": newline, "encoding": encoding}
        with open(tmp, mode, **kwargs) as fh:
            yield fh


def atomic_write_text(path, text, mode=None, newline=None, encoding=None):
    """Writes text to path atomically (mode: the permission bits, where given)."""
    with atomic_open(path, "w", newline=newline, encoding=encoding, permissions=mode) as fh:
        fh.write(text)


def atomic_write_bytes(path, data, mode=None):
    with atomic_open(path, "wb", permissions=mode) as fh:
        fh.write(data)
