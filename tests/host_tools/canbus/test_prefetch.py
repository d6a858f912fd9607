"""canbus.prefetch: an iterator on its own thread hands over its items in order, then its
exception, and stops (its clean-up run) when the caller stops early."""

import threading

import pytest

from host_tools.canbus.prefetch import prefetch


def test_items_in_order_then_the_exception():
    def items():
        yield from range(1000)
        raise ValueError("cut short")

    got = []
    with pytest.raises(ValueError, match="cut short"):
        for item in prefetch(items(), 3):
            got.append(item)
    assert got == list(range(1000))


def test_the_iterator_runs_on_another_thread():
    seen = []

    def items():
        seen.append(threading.current_thread())
        yield 1

    assert list(prefetch(items(), 1)) == [1]
    assert seen and seen[0] is not threading.current_thread()


def test_a_caller_that_stops_early_stops_the_producer():
    cleaned = threading.Event()
    produced = []

    def endless():
        try:
            n = 0
            while True:
                produced.append(n)
                yield n
                n += 1
        finally:
            cleaned.set()

    before = threading.active_count()
    reader = prefetch(endless(), 2)
    assert [next(reader) for _ in range(5)] == [0, 1, 2, 3, 4]
    reader.close()                      # the caller leaves: the thread ends, the generator's finally ran
    assert cleaned.is_set()
    assert threading.active_count() == before
    assert len(produced) <= 5 + 2 + 1   # never more than the queue's depth ahead (and one in hand)


def test_nested_prefetch_stops_both_threads():
    cleaned = threading.Event()

    def endless():
        try:
            while True:
                yield b"x"
        finally:
            cleaned.set()

    before = threading.active_count()
    outer = prefetch((len(x) for x in prefetch(endless(), 4)), 2)
    assert next(outer) == 1
    outer.close()
    assert cleaned.is_set() and threading.active_count() == before
