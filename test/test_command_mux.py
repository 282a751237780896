"""The plant's command inputs (ROS-free): parsing, priority and timeout selection, blocking,
and the lockstep answer count that tells a late answer from the next one."""

import pytest

from pitch_sim.base.validation import ParameterError
from pitch_sim.sim.command_mux import CommandMux, parse_inputs


def test_parse_inputs_priority_order_and_own_timeouts():
    assert parse_inputs(["pitch/input/pd", "pitch/moment@0.25"]) == [("pitch/input/pd", None),
                                                                     ("pitch/moment", 0.25)]
    for bad, rule in ((["a@0"], "> 0"), (["a@x"], "> 0"), (["a b"], "no spaces"), ([""], "TOPIC"),
                      (["a", "a@1"], "listed twice"), ([], "at least one")):
        with pytest.raises(ParameterError, match=rule):
            parse_inputs(bad)


def test_default_timeout_follows_command_timeout_unless_given():
    mux = CommandMux(["a", "b@0.2"], default_timeout=1.0)
    mux.configure(3.0)
    assert [i.timeout for i in mux] == [3.0, 0.2]


def test_awaited_is_the_highest_priority_present_input_and_blocking_skips_it():
    mux = CommandMux(["pitch/input/pd", "pitch/moment"])
    pd, moment = mux.inputs
    assert mux.awaited() is None
    mux.set_graph(moment, 3, ["intruder", "intruder", "pd_controller"], [])
    assert mux.awaited() is moment
    mux.set_graph(pd, 1, ["pd_controller"], ["pd_controller"])
    assert mux.awaited() is pd
    assert mux.set_graph(moment, 3, ["intruder", "pd_controller"], ["pd_controller"]) == "intruder"
    assert mux.blocked() == "pitch/moment: intruder"
    assert mux.set_graph(pd, 2, ["pd_controller", "other"], ["pd_controller"]) == "other"
    assert mux.awaited() is None  # the legitimate input is blocked too: nothing to wait for
    assert mux.set_graph(pd, 1, ["pd_controller"], ["pd_controller"]) == ""
    assert mux.awaited() is pd


def test_selected_is_the_highest_priority_live_input():
    mux = CommandMux(["joystick@0.2", "pd@1.0"])
    joystick, pd = mux.inputs
    joystick.last_mono, pd.last_mono = 10.0, 10.0
    assert mux.selected(10.1) is joystick
    assert mux.selected(10.5) is pd  # the joystick went quiet for longer than its 0.2 s
    assert mux.selected(11.5) is None  # both timed out: the plant's timeout policy
    joystick.blocked = "intruder"
    assert mux.selected(10.1) is pd


def answer(source, seq, source_ns=100, published_ns=0):
    return source.answer(seq, source_ns, published_ns)


def test_answers_are_matched_by_count_after_a_link_cut():
    """Three states went out during a cut (two timeouts); their answers arrive after it: the
    first two are stale, the third answers the newest state."""
    source = CommandMux(["pitch/moment"]).inputs[0]
    source.adopt()
    source.expect()
    assert answer(source, 1) == "answer"
    for _ in range(3):
        source.expect()
    source.timed_out()
    source.timed_out()
    assert [answer(source, s) for s in (2, 3, 4)] == ["stale", "stale", "answer"]
    assert answer(source, 5) == "unexpected"  # nothing owed


def test_owed_answers_are_bounded_by_the_writer_history():
    source = CommandMux(["pitch/moment"], depth=3).inputs[0]
    source.adopt()
    for _ in range(10):  # ten states during a long cut; only the last 3 are still deliverable
        source.expect()
    assert [answer(source, s) for s in (1, 2, 3)] == ["stale", "stale", "answer"]


def test_a_restarted_controller_owes_only_the_current_state():
    source = CommandMux(["pitch/moment"]).inputs[0]
    source.adopt()
    source.expect()
    assert answer(source, 500) == "answer"
    for _ in range(4):  # the controller died: four states timed out unanswered
        source.expect()
        source.timed_out()
    source.expect()
    # the new writer's sequence numbers start again; a leftover sent before the newest state
    # was published is stale by its source timestamp, then the fresh answer is taken
    assert answer(source, 1, source_ns=50, published_ns=80) == "stale"
    assert answer(source, 2, source_ns=90, published_ns=80) == "answer"


def test_a_wrong_count_restarts_after_two_suspect_timeouts():
    """A controller that skipped a state: the count says two are owed while only one is."""
    source = CommandMux(["pitch/moment"]).inputs[0]
    source.adopt()
    source.expect()
    source.expect()
    for seq in (1, 2):
        assert answer(source, seq) == "stale"  # the real answer, discarded
        source.timed_out()
        source.expect()
    assert answer(source, 3) == "answer"


def test_answers_dds_lost_for_good_are_no_longer_owed():
    """A jump in the writer's sequence numbers: those answers will never come."""
    source = CommandMux(["pitch/moment"]).inputs[0]
    source.adopt()
    source.expect()
    assert answer(source, 10) == "answer"
    source.expect()
    source.timed_out()
    source.expect()  # owed 2: the timed-out state's answer and the newest's
    assert answer(source, 12) == "answer"  # seq 11 was lost: only the newest was still owed


def test_the_first_answer_of_a_run_is_forgotten_when_its_wait_timed_out():
    source = CommandMux(["pitch/moment"]).inputs[0]
    source.adopt()
    source.expect()
    source.timed_out(first=True)  # e.g. written before the controller's writer matched the plant
    source.expect()
    assert answer(source, 7) == "answer"
