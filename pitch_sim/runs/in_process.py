"""The in-process layout: the nodes of a ``RunPlan`` composed in this process
(``nodes.composed.Composition``) with pitch-sim run's collector as one more peer; the plant
serves its in-process peers inline, so a lockstep step costs no process hop."""

from .plan import LoopResult, Watch


def run(plan, stop=None):
    """Execute ``plan`` (a runs.plan.RunPlan) in this process; returns a LoopResult. ``stop`` (a
    nodes.stop.StopRequest) ends it early, the recorder finishing its file."""
    import rclpy

    from ..nodes.collector import Collector
    from ..nodes.composed import Composition

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=plan.domain)
    for name in ("plant", "pd_controller", "recorder", "pitch_sim_collector"):
        # as with separate processes, whose output pitch-sim shows only on failure: warnings and errors
        rclpy.logging.set_logger_level(name, rclpy.logging.LoggingSeverity.WARN)
    names = ["plant"] + (["pd_controller"] if plan.closed_loop else []) + (["recorder"] if plan.record else [])
    composition = None
    try:
        composition = Composition(
            context, plant_args=ros_args_of(plan),
            controller_args=plan.controller_args() if plan.closed_loop else None,
            recorder_args=plan.recorder_args() if plan.record is not None else None,
            collector=lambda ctx: Collector(plan.depth, plan.collected_topic, plan.commands, context=ctx,
                                            use_global_arguments=False))
        watch = Watch(plan.timeout)
        composition.spin(stop, until=lambda: watch.expired(composition.collector.received()))
        collector = composition.collector
        diagnostics = {k: str(v) for k, v in composition.plant.diagnostics().items()}
        code = 0 if composition.plant.finished else 1
    finally:
        if composition is not None:
            composition.close()
        rclpy.try_shutdown(context=context)
    codes, logs = {"composed": code}, {"composed": "nodes: " + ", ".join(names)}
    recorder = composition.recorder if composition is not None else None
    if recorder is not None and recorder.failure is not None:  # (its summary went to stdout)
        codes["recorder"], logs["recorder"] = 2, f"recorder: error: {recorder.failure}"
    stopped_by = stop.signal if stop is not None and stop.requested else None
    return LoopResult(collector.trajectory(), diagnostics, codes, plan.domain,
                      collector.received() == plan.expected_states, logs, stopped_by,
                      gave_up=watch.gave_up)


def ros_args_of(plan):
    """The plant's ROS arguments without state_subscribers (the Composition counts its peers)."""
    from .plan import ros_args
    return ros_args(plan.scenario_path, plan.plant_params)
