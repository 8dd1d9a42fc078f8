"""How the local and Ray executors hand pending tasks to workers (``executors._Lanes``)."""

from __future__ import annotations

from cgb.run.executors import _Lanes


def _drain(lanes: _Lanes, order: list[int]) -> list[tuple[int, int]]:
    out = []
    for k in order:
        i = lanes.take(k)
        if i is not None:
            out.append((k, i))
    return out


def test_each_worker_starts_its_own_contiguous_block():
    lanes = _Lanes(10, 2)
    assert len(lanes) == 10
    assert _drain(lanes, [0, 1, 0, 1]) == [(0, 0), (1, 5), (0, 1), (1, 6)]
    assert len(lanes) == 6


def test_a_worker_with_its_block_done_takes_from_the_back_of_the_longest():
    lanes = _Lanes(9, 3)  # 0-2, 3-5, 6-8
    assert _drain(lanes, [0, 0, 0]) == [(0, 0), (0, 1), (0, 2)]
    assert lanes.take(2) == 6  # block 2 is 7-8 now, block 1 still 3-5 (the longest)
    assert lanes.take(0) == 5  # the back of block 1
    assert lanes.take(0) == 4  # 3-4 and 7-8: equally long, the first one
    assert lanes.take(0) == 8  # 3 and 7-8
    rest = sorted(i for i in iter(lambda: lanes.take(1), None))
    assert rest == [3, 7] and len(lanes) == 0 and lanes.take(2) is None


def test_every_task_is_handed_out_once_whatever_the_order():
    for n, w in [(0, 2), (1, 4), (7, 3), (24, 2), (5, 8)]:
        lanes = _Lanes(n, w)
        got = _drain(lanes, [k % w for k in range(3 * n + 5)] * 2)
        assert sorted(i for _, i in got) == list(range(n))


def test_a_task_put_back_comes_first_in_that_workers_block():
    lanes = _Lanes(6, 2)
    assert lanes.take(1) == 3
    lanes.put_back(1, 3)
    assert lanes.take(1) == 3 and lanes.take(1) == 4
