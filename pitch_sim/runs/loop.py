"""``run_loop``: a scenario file through the ROS nodes, planned by ``runs.plan`` and executed
by one of the layouts, ``runs.processes`` (default) or ``runs.in_process`` (``composed``)."""

from .plan import plan_run


def run_loop(scenario_path, *, domain_id=None, extra_plant_params=None, timeout=None, record=None,
             controller=True, verbose=False, composed=False, discovery="localhost", profile=None,
             external=(), stop=None, commands=False):
    """Run ``scenario_path`` (a ROS params file) through the plant and controller nodes.

    Separate processes (default) or, with ``composed``, the nodes composed in this process.
    extra_plant_params: {name: value} passed to the plant with ``-p``. timeout: wall seconds
    before giving up (default: no limit; a run is given up after ``plan.STALL`` s without a new
    state). controller: False runs open loop even if the file has a pd_controller section.
    record: MCAP path of a recorder. discovery: 'localhost' or 'subnet'; profile: Fast DDS XML
    (``dds.resolve``); external: nodes started on other hosts (``plan.EXTERNAL_NODES``), waited
    for by the plant. stop: a nodes.stop.StopRequest that ends the run early (pitch-sim run
    passes its own). commands: also collect pitch/moment for the result's command column when a
    flight-like model stands between command and moment (one more reader of the loop: only when
    the column is written).
    Returns a runs.plan.LoopResult.
    """
    plan = plan_run(scenario_path, domain_id, extra_plant_params, timeout, controller, discovery, profile,
                    external, composed, record, commands)
    if composed:
        from . import in_process
        return in_process.run(plan, stop)
    from . import processes
    return processes.run(plan, verbose, stop)
