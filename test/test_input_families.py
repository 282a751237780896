"""Property-based families of hostile inputs, one per input kind the other families miss (issue 17):
the flags of simulate, run (stopped where its processes would start), analyze, identify and
layouts, MCAP content written with the mcap and mcap_ros2 writers, the replay node's parameters
through its start-up and plan code (and one real replay node), and the output paths of every
writer. Each example is a case of bench/fuzz_inputs.py's generators (test/input_fuzzing.py) drawn
from hypothesis's random source, run in this process and judged by the case's oracle: refused in
one line, or accepted (noted where a note is required) with the answer that is known to be true —
no traceback, no silent wrong result."""

import re
import sys

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import input_fuzzing as fz

SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
#: The costly families do not shrink: a failing case is printed whole (its inputs are in its folder).
NO_SHRINK = dict(SETTINGS, phases=[Phase.explicit, Phase.generate])


@pytest.fixture(scope="module")
def refs(tmp_path_factory):
    return fz.References(tmp_path_factory.mktemp("refs"))


def judged(refs, tmp_path_factory, kind, rng):
    box = tmp_path_factory.mktemp("case")
    case = fz.KINDS[kind](rng, box, refs)
    release = fz.prepare(case, refs, 0)
    try:
        answer = fz.execute(case.request)
    finally:
        release()
    verdict, detail = fz.judge(case, answer)
    assert verdict in ("refused", "accepted", "noted"), f"{verdict}: {case.how}\n{' '.join(case.argv())}\n{detail}"
    return verdict


#: (kind, examples, shrink): the costly families do not shrink (NO_SHRINK).
FAMILIES = [("simulate flags", 25, True), ("run flags", 25, True), ("analyze flags", 20, True),
            ("identify flags", 15, False), ("layouts flags", 30, True), ("MCAP content", 8, False),
            ("replay parameters", 40, True), ("output paths", 20, False)]


@pytest.mark.parametrize("kind, examples, shrink", FAMILIES, ids=[kind for kind, _, _ in FAMILIES])
def test_family(refs, tmp_path_factory, kind, examples, shrink):
    """The kind's cases drawn by hypothesis: refused in one line or accepted as the oracle says
    (run flags: refused up front or planned as given; replay parameters: through start-up and plan)."""
    @settings(max_examples=examples, **(SETTINGS if shrink else NO_SHRINK))
    @given(rng=st.randoms(use_true_random=False))
    def family(rng):
        judged(refs, tmp_path_factory, kind, rng)

    family()


def test_the_replay_node_publishes_what_its_plan_says_and_refuses_in_one_line(refs, processes, tmp_path):
    """One real replay node: the log's moments from 1 µs on (its messages are 1 ns apart) at rate
    50: the count its plan gives and the log holds is published; a rate of 0 is refused in one
    line with exit status 2."""
    pytest.importorskip("rclpy")
    log, wrote = refs.log()
    params = {"path": str(log), "topics": "[pitch/moment]", "start_offset": "1e-6", "rate": "50.0"}
    planned = fz.execute({"mode": "replay", "params": params})
    assert planned["code"] == 0, planned["err"]
    first = min(lt for messages in wrote.values() for lt, _ in messages)
    count = sum(lt >= first + 1000 for lt, _ in wrote["/pitch/moment"])
    proc = processes.node("replay", params=params, name="replay_family")
    assert proc.wait(60) == 0, proc.log_path.read_text()
    text = proc.log_path.read_text()
    assert int(re.search(r"published (\d+) messages", text).group(1)) == planned["plan"]["count"] == count == 2501, text
    bad = processes.node("replay", params={**params, "rate": "0.0"}, name="replay_family_bad")
    assert bad.wait(60) == 2
    lines = [line for line in bad.log_path.read_text().splitlines() if line.strip()]
    assert lines == ["replay: error: rate=0.0 is invalid: must be in [0.001, 1000]"], lines
    refused = fz.execute({"mode": "replay", "params": {**params, "rate": "0.0"}})
    assert refused["code"] == 2 and refused["err"] == lines[0]


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
