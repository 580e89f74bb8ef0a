"""excavator_mj: a MuJoCo hydraulic excavator for identification and robust-control research.

Frame (used everywhere): planar x forward, z up, origin at the boom foot pin; joint angles
counter-clockwise positive in the x-z plane (MuJoCo hinge axis -y). SI units inside, radians.
Joint order everywhere: boom, arm, bucket.

The code follows the pipeline (docs/architecture.md)::

    plant/ -> identification/ -> synthesis/ -> task/ -> studies/ -> review/      (cli/ drives them)

The public names are importable from here (``excavator_mj.Simulator``,
``excavator_mj.hinfsyn``, ``excavator_mj.run_task``, ...), whatever room they live in, so
user code does not depend on the layout. They load on first use, which keeps
``import excavator_mj`` and the command line fast.
"""

from importlib import import_module as _import_module

__version__ = "0.1.0"

JOINTS = ("boom", "arm", "bucket")

#: controller kinds (excavator_mj.synthesis.controllers): P, P + feed-forward, + classical DOB, + H-infinity DOB
CONTROLLER_KINDS = ("p", "p+ff", "p+ff+dob", "p+ff+hinf-dob")

# public name -> module (relative to this package) that defines it
_PUBLIC = {
    # shared
    "UserError": "errors", "SimulationDiverged": "errors",
    # plant
    "Simulator": "plant.sim", "Record": "plant.record", "HydraulicCylinders": "plant.hydraulics",
    "Params": "plant.params", "PlantParams": "plant.params", "JointParams": "plant.params",
    "default_params": "plant.params", "load_params": "plant.params",
    "load_model": "plant.model", "tendon_jacobian": "plant.model",
    "Doublet": "plant.commands", "CommandTable": "plant.commands",
    "BatchSimulator": "plant.batch", "BatchResult": "plant.batch", "BatchSession": "plant.batch",
    "SoilModel": "plant.soil", "Digging": "plant.terrain",
    # identification
    "identify": "identification.identify", "identify_joint": "identification.identify",
    "IdentificationSettings": ("identification.identify", "Settings"),
    "write_identified_toml": ("identification.identify", "write_toml"),
    "fit_arx": "identification.arx", "ArxModel": "identification.arx", "fit_percent": "identification.arx",
    "reduce_arx": "identification.reduction", "second_order": "identification.reduction",
    # synthesis
    "hinfsyn": "synthesis.hinf", "hinf_norm": "synthesis.hinf", "generalized_plant": "synthesis.hinf",
    "HinfResult": "synthesis.hinf", "HinfError": "synthesis.hinf",
    "DOB": "synthesis.dob", "hinf_dob": "synthesis.dob", "classical_dob": "synthesis.dob",
    "dob_from_design": "synthesis.dob", "discretise": "synthesis.dob",
    "make_controller": "synthesis.controllers", "feedforward_coefficients": "synthesis.controllers",
    "Design": "synthesis.design", "JointDesign": "synthesis.design", "load_design": "synthesis.design",
    "parse_design": "synthesis.design", "analyse_design": "synthesis.design_analysis",
    # task
    "Kinematics": "task.kinematics", "JointReference": "task.trajectory", "straight_line": "task.trajectory",
    "quintic": "task.trajectory", "HarmonicLoad": "task.disturbance",
    "load_scenario": "task.scenario", "scenario_params": "task.scenario",
    "run_task": "task.runner", "TaskRun": "task.runner", "task_metrics": ("task.metrics", "metrics"),
    "pump_timing": "task.pump_timing", "dig_cycle": "task.trajectory",
    # studies
    "run_tasks": "studies.batch_runner", "parse_sweep_spec": ("studies.sweep", "parse_spec"),
    "expand_sweep": ("studies.sweep", "expand"),
    "robustness_study": ("studies.studies", "robustness"), "paper_conditions_study": ("studies.studies", "paper_conditions"),
    "run_dig_study": "studies.dig_study",
    # review
    "write_rrd": "review.recording", "task_figures": "review.figures",
}

__all__ = ["JOINTS", "CONTROLLER_KINDS", "__version__", *_PUBLIC]


def __getattr__(name):
    try:
        where = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'excavator_mj' has no attribute {name!r}") from None
    module, attr = (where, name) if isinstance(where, str) else where
    value = getattr(_import_module(f".{module}", __name__), attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
