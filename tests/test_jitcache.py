"""Cached kernels are dropped when any kernel source changes, and only then."""

from piezostage._jitcache import drop_stale_kernel_caches


def _tree(root):
    (root / "models" / "__pycache__").mkdir(parents=True)
    (root / "simulation" / "__pycache__").mkdir(parents=True)
    (root / "models" / "_kernels.py").write_text("A = 1\n")
    (root / "simulation" / "_kernels.py").write_text("B = 2\n")


def _cache_files(root):
    for sub, name in (("simulation", "_kernels._loop-10.py311.nbi"), ("simulation", "_kernels._loop-10.py311.1.nbc")):
        (root / sub / "__pycache__" / name).write_bytes(b"cached")
    (root / "simulation" / "__pycache__" / "_kernels.cpython-311.pyc").write_bytes(b"pyc")


def test_cache_dropped_on_change_only(tmp_path):
    _tree(tmp_path)
    _cache_files(tmp_path)
    assert drop_stale_kernel_caches(tmp_path)          # no stamp yet: unknown provenance, dropped
    cache = tmp_path / "simulation" / "__pycache__"
    assert sorted(p.name for p in cache.iterdir()) == ["_kernels.cpython-311.pyc"]
    _cache_files(tmp_path)
    assert not drop_stale_kernel_caches(tmp_path)      # nothing changed: the cache is kept
    assert len(list(cache.glob("*.nb?"))) == 2
    # an edit in *another* module (the inlined plant kernel) invalidates the loop's cache
    (tmp_path / "models" / "_kernels.py").write_text("A = 3\n")
    assert drop_stale_kernel_caches(tmp_path)
    assert list(cache.glob("*.nb?")) == []
    assert not drop_stale_kernel_caches(tmp_path)


def test_a_kernel_module_outside_the_packages_is_in_the_digest_and_dropped(tmp_path):
    """deploy/twin.py's cached lockstep inlines the simulator's kernels: an edit there drops its cache too"""
    _tree(tmp_path)
    (tmp_path / "deploy" / "__pycache__").mkdir(parents=True)
    (tmp_path / "deploy" / "twin.py").write_text("C = 1\n")
    twin_cache = tmp_path / "deploy" / "__pycache__" / "twin._lockstep-69.py311.nbi"
    other = tmp_path / "deploy" / "__pycache__" / "c_export.cpython-311.pyc"
    drop_stale_kernel_caches(tmp_path)
    twin_cache.write_bytes(b"cached")
    other.write_bytes(b"pyc")
    assert not drop_stale_kernel_caches(tmp_path)
    (tmp_path / "simulation" / "_kernels.py").write_text("B = 5\n")   # the kernels it inlines changed
    assert drop_stale_kernel_caches(tmp_path)
    assert not twin_cache.exists() and other.exists()
    twin_cache.write_bytes(b"cached")
    (tmp_path / "deploy" / "twin.py").write_text("C = 2\n")           # its own source changed
    assert drop_stale_kernel_caches(tmp_path)
    assert not twin_cache.exists()


def test_every_module_with_cached_kernels_is_watched():
    """a module that defines a cached numba kernel is in KERNEL_PACKAGES or KERNEL_MODULES (otherwise an edit of
    a kernel it inlines would leave its cache stale: numba only checks the module's own time stamp)"""
    from pathlib import Path

    import piezostage
    from piezostage._jitcache import KERNEL_MODULES, KERNEL_PACKAGES

    root = Path(piezostage.__file__).resolve().parent
    unwatched = []
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root)
        if rel.parts[0] in KERNEL_PACKAGES or rel.as_posix() in KERNEL_MODULES:
            continue
        if "cache=True" in f.read_text(encoding="utf-8"):
            unwatched.append(rel.as_posix())
    assert unwatched == [], unwatched
