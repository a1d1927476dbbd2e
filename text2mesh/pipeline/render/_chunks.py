"""The one chunking of both rasterizers: ragged candidates, expanded a memory budget at a time.

The view rasterizer visits the pixels of covered row spans and the UV rasterizer the texels of face
boxes; either way an item ``i`` (a span, a face) owns ``counts[i]`` candidates, and expanding them
all at once would hold every candidate of a big mesh (or a big triangle) in memory. Both walk the
items in order through :func:`candidate_chunks`, a budget of candidates at a time, so what a budget
means (and that a single item larger than it still gets its turn, alone) is decided in one place.
"""

from __future__ import annotations

from typing import Iterator

import torch

__all__ = ["candidate_chunks"]


def candidate_chunks(counts: torch.Tensor, budget: int) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """Every candidate of every item, as runs of consecutive items whose candidates fit ``budget``.

    A run holds as many items as fit (at least one, so an item with more than ``budget`` candidates
    forms a run of its own); runs without candidates are skipped. Concatenated, the runs are the
    candidates of item 0, then of item 1, and so on: the chunking never changes what is computed,
    only how much of it is held at once.

    Args:
        counts: ``[N]`` int64, candidates per item (>= 0), on the device the candidates live on.
        budget: the most candidates a run holds when it has more than one item (>= 1).

    Yields:
        ``(owner [M] int64, local [M] int64)`` per run: each candidate's item (an index into
        ``counts``) and its index ``0 .. counts[owner] - 1`` within that item.
    """
    ends = counts.cumsum(0)
    device = counts.device
    lo = 0
    while lo < len(counts):
        begin = ends[lo] - counts[lo]  # candidates before this run
        hi = max(int(torch.searchsorted(ends, begin + budget, right=True)), lo + 1)
        run = counts[lo:hi]
        total = int(run.sum())
        if total:
            owner = torch.repeat_interleave(torch.arange(lo, hi, device=device), run, output_size=total)
            # each item's first candidate within the run, subtracted from the run's running index
            starts = ends[lo:hi] - run - begin
            local = torch.arange(total, device=device) - starts.index_select(0, owner - lo)
            yield owner, local
        lo = hi
