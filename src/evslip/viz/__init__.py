"""Figures and reports drawn from evslip results (matplotlib, Agg backend; self-contained HTML),
and the live Rerun view of the slip loop (:mod:`evslip.viz.rerun_view`, the ``view`` extra).

Every public name is importable from the package (``from evslip.viz import plot_detection``),
loaded on first use: importing the package imports neither matplotlib nor rerun.
"""

from evslip.core.lazy import lazy_exports

#: The public names of the stage and the module each lives in.
_EXPORTS = {
    "evslip.viz.slip_figure": (
        "plot_detection",
    ),
    "evslip.viz.control_surface": (
        "plot_control_surface",
    ),
    "evslip.viz.experiment_figures": (
        "task_figure", "trial_figure", "confusion_figure", "bar_figure",
    ),
    "evslip.viz.report": (
        "Table", "Section", "render_report", "write_report",
    ),
    "evslip.viz.rerun_view": (
        "RerunView", "ViewedPipeline", "WebViewer", "watch", "open_recording", "blueprint",
        "log_detection", "log_runlog", "log_sim_folder", "read_sim_folder", "is_sim_folder",
        "detection_rows", "Destination", "view_run", "view_path", "DetectSettings",
        "read_rrd_scalars", "read_rrd_states", "read_rrd_images", "screenshot", "EventImager",
        "ENTITIES", "EVENT_CLASSES", "start_view", "open_destination", "web_viewer_message",
        "view_report_text",
    ),
}
__all__, __getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)
