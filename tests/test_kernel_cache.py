"""perception.kernel_cache: numba caches are dropped when any source of the package changed, kept otherwise, and
a kernel that calls another module's kernel then sees that module's new code."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from perception.kernel_cache import STAMP_NAME, drop_stale_kernel_caches, sources_fingerprint


def _package(root: Path) -> list[Path]:
    (root / "sub" / "__pycache__").mkdir(parents=True)
    (root / "__pycache__").mkdir()
    (root / "a.py").write_text("x = 1\n")
    (root / "sub" / "b.py").write_text("y = 2\n")
    return _caches(root)


def _caches(root: Path) -> list[Path]:
    files = [root / "__pycache__" / "a.f-3.py311.nbi", root / "__pycache__" / "a.f-3.py311.1.nbc",
             root / "sub" / "__pycache__" / "b.g-1.py311.nbi"]
    for f in files:
        f.write_bytes(b"cache")
    return files


def test_caches_go_when_a_source_changes_and_stay_otherwise(tmp_path: Path) -> None:
    files = _package(tmp_path)
    pyc = tmp_path / "__pycache__" / "a.cpython-311.pyc"
    pyc.write_bytes(b"bytecode")
    assert drop_stale_kernel_caches(tmp_path)  # no stamp yet: the caches' sources are unknown
    assert not any(f.exists() for f in files) and pyc.exists()
    assert (tmp_path / "__pycache__" / STAMP_NAME).read_text() == sources_fingerprint(tmp_path)
    files = _caches(tmp_path)
    assert not drop_stale_kernel_caches(tmp_path)
    assert all(f.exists() for f in files)
    b = tmp_path / "sub" / "b.py"
    st = b.stat()
    b.write_text("y = 3\n")  # same size: the modification time tells
    os.utime(b, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert drop_stale_kernel_caches(tmp_path)
    assert not any(f.exists() for f in files)
    assert not drop_stale_kernel_caches(tmp_path)


def test_a_new_source_file_counts_as_a_change(tmp_path: Path) -> None:
    _package(tmp_path)
    drop_stale_kernel_caches(tmp_path)
    files = _caches(tmp_path)
    (tmp_path / "c.py").write_text("")
    assert drop_stale_kernel_caches(tmp_path)
    assert not any(f.exists() for f in files)


def test_a_caller_in_another_module_sees_the_callees_new_code(tmp_path: Path) -> None:
    """numba alone would run the cached caller with the callee as first compiled (prints 1 twice)."""
    pkg = tmp_path / "kpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(textwrap.dedent("""
        from pathlib import Path
        from perception.kernel_cache import drop_stale_kernel_caches
        drop_stale_kernel_caches(Path(__file__).resolve().parent)
    """))
    callee = "from numba import njit\n\n@njit(cache=True)\ndef f():\n    return {}\n"
    (pkg / "a.py").write_text(callee.format(1))
    (pkg / "b.py").write_text("from numba import njit\n\nfrom kpkg.a import f\n\n\n@njit(cache=True)\ndef g():\n"
                              "    return f()\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).resolve().parents[1])])}
    env.pop("NUMBA_CACHE_DIR", None)

    def run() -> str:
        out = subprocess.run([sys.executable, "-c", "from kpkg.b import g; print(g())"], env=env, cwd=tmp_path,
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()

    assert run() == "1"
    assert list(pkg.glob("__pycache__/b.g-*.nbi"))  # cached
    st = (pkg / "a.py").stat()
    (pkg / "a.py").write_text(callee.format(2))
    os.utime(pkg / "a.py", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert run() == "2"
