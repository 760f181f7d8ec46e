"""heap_reuse keeps large blocks in the heap (no page faults on reuse) and puts glibc's
defaults back when the last user leaves. Measured with the process's minor page faults
on a block from libc's malloc, as finufft allocates its grid (numpy asks the kernel for
huge pages, which hides the effect): a fresh 128 MiB block costs ~32k of them (4 KiB
pages), a reused one almost none."""

import ctypes
import resource
import threading

import pytest

from fluxprobe.probing import heap

pytestmark = pytest.mark.skipif(not heap._glibc(), reason="glibc only")

N = 128 << 20  # bytes


def _faults_of_touching_a_fresh_block() -> int:
    libc = heap._glibc()
    libc.malloc.restype = ctypes.c_void_p
    libc.malloc.argtypes = [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    p = libc.malloc(N)
    assert p
    ctypes.memset(p, 1, N)  # touch every page
    libc.free(p)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0


def test_large_blocks_are_reused_inside_and_mmapped_again_outside():
    assert not heap.active()
    with heap.heap_reuse():
        assert heap.active()
        _faults_of_touching_a_fresh_block()  # the heap grows once
        inside = min(_faults_of_touching_a_fresh_block() for _ in range(3))
    assert not heap.active()
    outside = min(_faults_of_touching_a_fresh_block() for _ in range(3))
    pages = N // 4096
    assert inside < pages // 20, (inside, pages)
    assert outside > pages // 2, (outside, pages)  # defaults back: mmap, faults again


def test_nested_and_concurrent_users_share_one_setting():
    gate, done = threading.Event(), threading.Event()

    def other():
        with heap.heap_reuse():
            gate.set()
            done.wait(10)

    t = threading.Thread(target=other)
    t.start()
    gate.wait(10)
    with heap.heap_reuse():
        with heap.heap_reuse():
            assert heap.active()
        assert heap.active()
    assert heap.active()  # the other thread is still inside
    done.set()
    t.join()
    assert not heap.active()


def test_threads_started_after_share_main_arena_reuse_their_blocks_too():
    """In a thread arena glibc mmaps any block above 64 MiB whatever M_MMAP_MAX says; the
    CLI's share_main_arena (before any thread exists) sends threads to the main arena. In a
    fresh process, as the CLI runs it."""
    import subprocess
    import sys

    code = """
import threading, tests.probing.test_heap as t
from fluxprobe.probing import heap
import sys
share = sys.argv[1] == "1"
if share:
    assert heap.share_main_arena()
out = []
def work():
    with heap.heap_reuse():
        t._faults_of_touching_a_fresh_block()
        out.append(min(t._faults_of_touching_a_fresh_block() for _ in range(3)))
th = threading.Thread(target=work); th.start(); th.join()
print(out[0])
"""
    pages = N // 4096
    faults = {}
    for share in ("0", "1"):
        run = subprocess.run(
            [sys.executable, "-c", code, share], capture_output=True, text=True, timeout=120
        )
        assert run.returncode == 0, run.stderr
        faults[share] = int(run.stdout.split()[-1])
    assert faults["0"] > pages // 2, faults  # a thread arena: mmapped every time
    assert faults["1"] < pages // 20, faults  # the main arena: reused


def test_release_trims_only_above_the_free_threshold():
    libc = heap._glibc()
    libc.malloc.restype = ctypes.c_void_p
    libc.malloc.argtypes = [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    assert not heap.release()  # outside heap_reuse: nothing to do
    with heap.heap_reuse():
        small = libc.malloc(N)
        ctypes.memset(small, 1, N)
        libc.free(small)
        if heap.free_bytes() <= heap.TRIM_FREE_BYTES:
            assert not heap.release()
        big = libc.malloc(heap.TRIM_FREE_BYTES + N)
        ctypes.memset(big, 1, heap.TRIM_FREE_BYTES + N)
        libc.free(big)
        assert heap.free_bytes() > heap.TRIM_FREE_BYTES
        assert heap.release()
