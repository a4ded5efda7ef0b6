"""The loop-side mailboxes of the service runtime: newest-value slots and bounded inboxes."""

from __future__ import annotations

import threading
import time

from services.runtime import Inbox, LatestSlot


def test_latest_slot_gives_the_newest_value_once() -> None:
    slot: LatestSlot[int] = LatestSlot()
    assert slot.take() is None
    for v in (1, 2, 3):
        slot.put(v)
    assert slot.take() == 3
    assert slot.take() is None  # taken: nothing newer yet


def test_latest_slot_wait_wakes_on_a_put_from_another_thread_and_times_out_otherwise() -> None:
    slot: LatestSlot[str] = LatestSlot()
    t0 = time.monotonic()
    assert slot.wait(0.05) is None
    assert time.monotonic() - t0 >= 0.04
    threading.Timer(0.02, slot.put, args=("state 7",)).start()
    assert slot.wait(2.0) == "state 7"


def test_latest_slot_keeps_a_bounded_backlog_when_nobody_takes() -> None:
    slot: LatestSlot[int] = LatestSlot(backlog=4)
    for v in range(1000):
        slot.put(v)
    assert slot._queue.qsize() <= 5
    assert slot.take() == 999


def test_inbox_keeps_order_and_counts_what_it_dropped() -> None:
    inbox: Inbox[int] = Inbox(maxlen=3)
    assert inbox.drain() == []
    for v in range(5):
        inbox.put(v)
    assert inbox.drain() == [2, 3, 4] and inbox.dropped == 2
