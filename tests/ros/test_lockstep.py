"""glamr_ros.graph.lockstep.FlowWindow: the player's in-flight bookkeeping (no DDS)."""

from __future__ import annotations

import threading
import time

import pytest

from glamr_ros.graph.lockstep import (
    FlowWindow,
    chain_needs,
    chain_shortfalls,
    decode_done,
    decode_ready,
    encode_done,
    encode_ready,
)


def test_window_fills_and_cumulative_ack_frees_it() -> None:
    w = FlowWindow(window=3, consumers=1)
    for s in (10, 20, 30):
        assert w.wait_room(0.0)
        w.sent(s)
    assert w.in_flight == 3 and not w.wait_room(0.01)
    w.ack("/a", 20)  # acks 10 and 20
    assert w.in_flight == 1 and w.wait_room(0.0)
    w.ack("/a", 15)  # an older ack changes nothing
    assert w.in_flight == 1
    w.ack("/a", 30)
    assert w.wait_drained(0.0)


def test_every_consumer_must_ack() -> None:
    w = FlowWindow(window=2, consumers=2)
    w.sent(1)
    w.sent(2)
    w.ack("/fast", 2)
    assert w.in_flight == 2  # the slow consumer has not acked yet
    w.ack("/slow", 1)
    assert w.in_flight == 1
    w.ack("/slow", 2)
    assert w.in_flight == 0 and w.consumer_ids == ["/fast", "/slow"]


def test_wait_room_wakes_on_ack_from_another_thread() -> None:
    w = FlowWindow(window=1, consumers=1)
    w.sent(5)
    threading.Timer(0.05, w.ack, args=("/a", 5)).start()
    t0 = time.monotonic()
    assert w.wait_room(2.0)
    assert time.monotonic() - t0 < 1.0


def test_bad_sizes_and_done_round_trip() -> None:
    with pytest.raises(ValueError):
        FlowWindow(0, 1)
    assert decode_done(encode_done({"/a": 3, "/b": 0})) == {"/a": 3, "/b": 0}


def test_ready_round_trip_and_the_check_between_consumers() -> None:
    text = encode_ready("/stage", ["/in"], {"/out": 1, "/side": 0})
    assert decode_ready(text) == ("/stage", ["/in"], {"/out": 1, "/side": 0})
    assert decode_ready(encode_ready("/old", ["/in"])) == ("/old", ["/in"], {})  # no publishers
    declared = {"/stage": ["/in"], "/next": ["/out"], "/recorder": ["/in", "/out"]}
    pubs = {"/stage": {"/out": 1, "/side": 0}, "/next": {"/final": 0}}
    # /out is declared by /next and /recorder but matched once; nobody declared /side, /final
    assert chain_shortfalls(declared, pubs) == {"/stage": {"/out": (1, 2)}}
    assert chain_needs(declared, pubs) == {"/stage": {"/out": (1, 2)}}  # the topics checked
    pubs["/stage"]["/out"] = 3  # more matches than declarations (an undeclared reader): fine
    assert chain_shortfalls(declared, pubs) == {}
    # a consumer's own subscription to a topic it publishes does not count (the optimizer's /tf)
    assert chain_shortfalls({"/opt": ["/tf"]}, {"/opt": {"/tf": 0}}) == {}


def test_a_recorder_of_every_topic_is_waited_for_on_every_consumer_output() -> None:
    """A declaration with ALL_TOPICS (the recorder without a topic list) needs a match on every
    topic the other consumers publish, also one it has not discovered (nor declared) yet: the
    stages' first outputs reach it. Its own publishers and the player's topics are not
    affected."""
    from glamr_ros.graph.lockstep import ALL_TOPICS, subscription_needs

    declared = {"/infiller": ["/obs"], "/traj": ["/motion"], "/recorder": ["/obs", ALL_TOPICS]}
    pubs = {"/infiller": {"/motion": 1, "/diagnostics": 0}, "/traj": {"/traj_out": 0},
            "/recorder": {"/rec_side": 0}}  # fmt: skip
    assert chain_shortfalls(declared, pubs) == {
        "/infiller": {"/motion": (1, 2), "/diagnostics": (0, 1)}, "/traj": {"/traj_out": (0, 1)}}
    pubs = {"/infiller": {"/motion": 2, "/diagnostics": 1}, "/traj": {"/traj_out": 1},
            "/recorder": {"/rec_side": 0}}  # fmt: skip
    assert chain_shortfalls(declared, pubs) == {}
    # the player's own topics: only explicit declarations count (the recorder subscribes to the
    # planned topics by name; /clock it never records)
    assert subscription_needs(declared, ["/obs", "/clock"]) == {"/obs": 2, "/clock": 0}
