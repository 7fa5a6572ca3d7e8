"""The suite's guard against stale numba caches (the root ``conftest.py``): it drops them when the sources change."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _guard() -> Callable[[Path, Path], bool]:
    spec = importlib.util.spec_from_file_location("root_conftest_guard", ROOT / "conftest.py")
    assert spec is not None
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module.drop_stale_numba_caches  # type: ignore[no-any-return]


def test_caches_are_dropped_when_a_source_changes_and_kept_otherwise(tmp_path: Path) -> None:
    drop = _guard()
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "kernels.py").write_text("x = 1\n")
    stamp = pkg / "__pycache__" / "stamp"
    cached = [pkg / "__pycache__" / "kernels.f-1.py311.nbi", pkg / "__pycache__" / "kernels.f-1.py311.1.nbc"]
    for f in cached:
        f.write_bytes(b"machine code")
    assert drop(pkg, stamp)  # no stamp yet: nothing proves the caches match the sources
    assert not any(f.exists() for f in cached) and stamp.is_file()
    for f in cached:
        f.write_bytes(b"machine code")
    assert not drop(pkg, stamp)  # same sources: the caches stay
    assert all(f.exists() for f in cached)
    (pkg / "callee.py").write_text("y = 2\n")  # another file changed: a cached caller could hold its old code
    assert drop(pkg, stamp)
    assert not any(f.exists() for f in cached)
