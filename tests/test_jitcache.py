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
