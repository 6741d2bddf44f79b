"""The SE(2) search's open lists, compiled: binary heaps of `(f, g, node)` entries in
`(2, Q)` arrays (one row per queue) with their sizes in `size (2,)`, ordered as Python's
tuples are (f, then g, then node), so that they pop what `heapq` popped."""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def _less(hf, hg, hn, q, i, j):
    if hf[q, i] != hf[q, j]:
        return hf[q, i] < hf[q, j]
    if hg[q, i] != hg[q, j]:
        return hg[q, i] < hg[q, j]
    return hn[q, i] < hn[q, j]


@njit(cache=True)
def _swap(hf, hg, hn, q, i, j):
    hf[q, i], hf[q, j] = hf[q, j], hf[q, i]
    hg[q, i], hg[q, j] = hg[q, j], hg[q, i]
    hn[q, i], hn[q, j] = hn[q, j], hn[q, i]


@njit(cache=True)
def heap_push(hf, hg, hn, size, q, f, g, node):
    """Push `(f, g, node)` on queue `q` (ordered as Python's tuples: f, then g, then node);
    the caller makes room (`size[q] < hf.shape[1]`)."""
    i = size[q]
    hf[q, i], hg[q, i], hn[q, i] = f, g, node
    size[q] = i + 1
    while i > 0:
        parent = (i - 1) >> 1
        if _less(hf, hg, hn, q, i, parent):
            _swap(hf, hg, hn, q, i, parent)
            i = parent
        else:
            break


@njit(cache=True)
def heap_pop(hf, hg, hn, size, q):
    """Pop queue `q`'s least entry: `(f, g, node)`."""
    n = size[q] - 1
    f, g, node = hf[q, 0], hg[q, 0], hn[q, 0]
    hf[q, 0], hg[q, 0], hn[q, 0] = hf[q, n], hg[q, n], hn[q, n]
    size[q] = n
    i = 0
    while True:
        left = 2 * i + 1
        if left >= n:
            break
        best = left
        if left + 1 < n and _less(hf, hg, hn, q, left + 1, left):
            best = left + 1
        if _less(hf, hg, hn, q, best, i):
            _swap(hf, hg, hn, q, best, i)
            i = best
        else:
            break
    return f, g, node
