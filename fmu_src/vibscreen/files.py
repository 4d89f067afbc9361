"""Writing the project's files: whole or not at all, and TOML values.

A file is written to a temporary name in its own folder and renamed into place (rename
is atomic on one file system), so a failure or an interruption leaves the previous file
or none, never a partial one. Files get mode 0644 (mkstemp's 0600 would hide them from
other users of a shared run folder).
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

__all__ = ["write_bytes_atomically", "write_text_atomically", "write_json_atomically", "toml_string", "toml_value"]


def write_bytes_atomically(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=str(path.parent), prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_text_atomically(path: str | Path, text: str) -> Path:
    return write_bytes_atomically(path, text.encode("utf-8"))


def write_json_atomically(path: str | Path, data, indent: int = 2) -> Path:
    return write_text_atomically(path, json.dumps(data, indent=indent) + "\n")


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string. A JSON string is one once DEL is escaped too (TOML
    forbids it raw); ensure_ascii off, because JSON's surrogate pairs for characters
    beyond U+FFFF are not TOML."""
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(v) -> str:
    """A bool, number, string or list of them as a TOML value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as a TOML value")
