"""Sample counters: the IMU frames' wrapped Counter unwrapped to the full sample counter,
bounded by the ImuSync frames around each frame (see ``full_counters``), and stale
re-sends told from frames a turn ahead (``not_stale``) or from the frames the syncs
around them allow (``outside_sync_window``).
"""

from __future__ import annotations

import numpy as np

from host_tools.contract.e2e import counter_mod

SYNC_WINDOW_SAMPLES = 64      # frames of samples up to this far before an ImuSync may still follow it
NO_SYNC = np.iinfo(np.int64).min // 4


def full_counters(low: np.ndarray, modulus: int, previous_full: int | None,
                  previous_sync: np.ndarray, next_sync: np.ndarray,
                  sync_slot: np.ndarray | None = None) -> np.ndarray:
    """Full sample counters of one message's frames (in log order, increasing) from their
    counters modulo ``modulus``.

    ``previous_sync`` / ``next_sync``: SampleCounter of the latest ImuSync before and the
    first after each frame (``NO_SYNC`` when none). ImuSync names the latest sample sent,
    so a frame between two syncs has a counter in ``[previous - W, next + W]`` (W =
    ``SYNC_WINDOW_SAMPLES``, for frames queued out of order). A frame is resolved as the
    largest counter <= ``next + W`` with its low bits when that interval is shorter than
    ``modulus``, or when an unbroken run of frames (each the previous + 1) joins it to
    the last frame before the next sync (``sync_slot``: which sync precedes each frame,
    frames of one slot lie between the same two syncs). The others follow by continuity
    from the frame before (each step the forward distance mod ``modulus``, a whole turn
    when the value repeats), raised by whole turns where they fall below
    ``previous - W`` (more than ``modulus`` samples lost together with the syncs).
    """
    low = np.asarray(low, dtype=np.int64)
    n = low.size
    if n == 0:
        return low.copy()
    has_previous, has_next = previous_sync != NO_SYNC, next_sync != NO_SYNC
    upper = next_sync + SYNC_WINDOW_SAMPLES
    resolved = counter_mod(np.subtract(upper, low), modulus, in_place=True)
    np.subtract(upper, resolved, out=resolved)
    narrow = np.subtract(next_sync, previous_sync, out=upper) < modulus - 2 * SYNC_WINDOW_SAMPLES
    narrow &= has_previous
    resolvable = has_next & narrow
    if resolvable.all():   # the usual chunk: every frame resolved by its syncs, none by continuity
        return raise_to_bound(resolved, np.subtract(previous_sync, SYNC_WINDOW_SAMPLES, out=upper), modulus)
    steps = counter_mod(np.diff(low), modulus)
    steps[steps == 0] = modulus
    slot = np.zeros(n, np.int64) if sync_slot is None else np.asarray(sync_slot)
    run = np.concatenate([[0], np.cumsum(steps != 1)])
    breaks = slot[1:] != slot[:-1]        # slot is non-decreasing: the last frame of each one's slot
    last_of_slot = np.append(np.flatnonzero(breaks), n - 1)[np.concatenate([[0], np.cumsum(breaks)])]
    resolvable |= has_next & (run == run[last_of_slot])
    distance = np.concatenate([[0], np.cumsum(steps)])  # from frame 0 to frame i
    anchor = np.maximum.accumulate(np.where(resolvable, np.arange(n), -1))
    if previous_full is not None:
        first = previous_full + (int(np.mod(low[0] - previous_full, modulus)) or modulus)
    elif resolvable.any():
        k = int(np.argmax(resolvable))
        first = int(resolved[k] - distance[k])
    else:
        first = int(low[0])
    full = np.where(anchor >= 0, resolved[np.maximum(anchor, 0)] + distance - distance[np.maximum(anchor, 0)],
                    first + distance)
    return raise_to_bound(full, np.where(has_previous, previous_sync - SYNC_WINDOW_SAMPLES, NO_SYNC), modulus)


def consecutive_full_counters(low: np.ndarray, modulus: int, floor: int, sync_counter: np.ndarray,
                              between: np.ndarray) -> np.ndarray | None:
    """The full counters ``LogDecoder._place`` gives the usual frames, worked out on the syncs
    instead of frame by frame; None when the frames are not such (then the general way).

    The usual frames: each Counter the one before + 1 (mod ``modulus``), every frame between
    two syncs of ``sync_counter`` close enough to place it for certain (``between_close_syncs``;
    ``between``: the frames before the first sync, between each two, after the last), and the
    first one newer than ``floor``. Such frames are all kept (between close syncs, a stale
    Counter does not drop a frame). Their counters are ``f + arange(n)`` (``f``: the first
    frame's, as ``full_counters`` resolves it) exactly when, for each two syncs (counters p, q)
    with frames between them, those frames lie in ``[p - W, q + W]``: each is then the one
    counter with its low bits in ``(q + W - modulus, q + W]`` (``full_counters``' resolution),
    none below ``p - W`` (nothing to raise), each newer than the one before.
    """
    n = low.size
    if n == 0:
        return None
    steps = np.subtract(low[1:], low[:-1])
    if not (counter_mod(steps, modulus, in_place=True) == 1).all():
        return None
    used = between > 0   # (between[k]: the frames after sync k - 1 and before sync k)
    previous = np.concatenate([[NO_SYNC], sync_counter])[used]
    following = np.concatenate([sync_counter, [NO_SYNC]])[used]
    count = between[used]
    if not between_close_syncs(previous, following, modulus).all():
        return None
    upper = following + SYNC_WINDOW_SAMPLES
    first_full = int(upper[0]) - (int(upper[0]) - int(low[0])) % modulus
    first = first_full + (np.cumsum(count) - count)   # the first frame's counter between each two syncs
    if not ((first >= previous - SYNC_WINDOW_SAMPLES) & (first + count - 1 <= upper)).all() or first_full <= floor:
        return None
    return np.arange(first_full, first_full + n, dtype=np.int64)


def not_stale(low: np.ndarray, modulus: int, previous_low: int | None) -> np.ndarray:
    """Bool mask of the frames to keep: a Counter at most ``SYNC_WINDOW_SAMPLES`` behind
    the last kept one (mod ``modulus``) is an old frame sent again, not a turn ahead."""
    keep = np.ones(low.size, dtype=bool)
    kept = None   # the rows kept so far (None: every row, the usual case, which needs no index)
    for _ in range(SYNC_WINDOW_SAMPLES):  # each pass drops the first frame of every stale run
        kept_low = low if kept is None else low[kept]
        if not kept_low.size:
            break
        before = np.empty_like(kept_low)
        before[0] = kept_low[0] - 1 if previous_low is None else previous_low
        before[1:] = kept_low[:-1]
        behind = counter_mod(np.subtract(before, kept_low, out=before), modulus, in_place=True)
        stale = (behind >= 1) & (behind <= SYNC_WINDOW_SAMPLES)
        if not stale.any():
            break
        first_of_run = stale.copy()
        first_of_run[1:] &= ~stale[:-1]
        keep[np.flatnonzero(first_of_run) if kept is None else kept[first_of_run]] = False
        kept = np.flatnonzero(keep)
    return keep


def between_close_syncs(previous_sync: np.ndarray, next_sync: np.ndarray, modulus: int) -> np.ndarray:
    """Bool mask of the frames between two ImuSync close enough to place them for certain:
    both known, and the window ``[previous - W, next + W]`` shorter than ``modulus``."""
    return ((previous_sync != NO_SYNC) & (next_sync != NO_SYNC)
            & (next_sync - previous_sync + 2 * SYNC_WINDOW_SAMPLES < modulus))


def outside_sync_window(low: np.ndarray, modulus: int, previous_sync: np.ndarray,
                        next_sync: np.ndarray) -> np.ndarray:
    """Bool mask of the frames between close syncs (``between_close_syncs``) whose Counter
    (mod ``modulus``) no counter in ``[previous - W, next + W]`` has: no frame sent in that
    interval, so an old frame sent again (more than W samples late). Its placement by the
    syncs in ``full_counters`` would be below ``previous - W``, raised a whole turn above
    ``next + W``."""
    upper = next_sync + SYNC_WINDOW_SAMPLES
    below_upper = counter_mod(upper - np.asarray(low, dtype=np.int64), modulus, in_place=True)   # upper - placement
    return between_close_syncs(previous_sync, next_sync, modulus) & (
        below_upper > upper - (previous_sync - SYNC_WINDOW_SAMPLES))


def raise_to_bound(full: np.ndarray, lower_bound: np.ndarray, modulus: int) -> np.ndarray:
    """Raise each full counter by whole turns of ``modulus`` to reach its lower bound (a
    non-decreasing bound such as the latest ImuSync), the raise kept for every later
    counter: a turn lost once (more than ``modulus`` samples missing) stays lost."""
    if full.size == 0 or (full >= lower_bound).all():   # (the usual chunk: nothing to raise)
        return full
    turns = np.maximum(0, -((full - lower_bound) // modulus))  # ceil((bound - full) / modulus)
    return full + np.maximum.accumulate(turns) * modulus
