"""Suite-wide setup: drop numba caches that could be stale before anything imports ``cbf_gym``.

numba's ``cache=True`` keys a kernel's cache on its own file only: a kernel whose file is unchanged keeps the machine
code of the callees it was compiled with, even after a callee's file changed (numba documents this). After an edit
to any module of the package the suite would then test old code. So when the package's sources differ from those the
caches were built from (a digest kept beside them), every cached kernel of the package is dropped and recompiled.
A clean checkout (CI) has no caches and is unaffected; an installed wheel's files all change together.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

PACKAGE = Path(__file__).parent / "cbf_gym"
STAMP = PACKAGE / "__pycache__" / "numba-sources.sha256"


def drop_stale_numba_caches(package: Path = PACKAGE, stamp: Path = STAMP) -> bool:
    """Delete the package's numba cache files if its sources changed since they were built; whether it did."""
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    value = digest.hexdigest()
    if stamp.is_file() and stamp.read_text() == value:
        return False
    for cached in (*package.rglob("__pycache__/*.nbi"), *package.rglob("__pycache__/*.nbc")):
        cached.unlink(missing_ok=True)
    stamp.parent.mkdir(parents=True, exist_ok=True)
    stamp.write_text(value)
    return True


drop_stale_numba_caches()
