"""Stage 2: the online MPC problem (LinDistFlow, DR-CVaR margins, decision rule, tubes)."""

from wdrmpc.mpc._dr import (
    DRTerms,
    PerSampleDR,
    ProjectedDR,
    StepCols,
    StepEntries,
    build_projected_dr,
    per_sample_reformulation,
)
from wdrmpc.mpc._family_rows import place_rows
from wdrmpc.mpc._grid import HIGHS_OPTIONS_PHASE, GridModel, PhaseGrid, TreeGrid
from wdrmpc.mpc._level_dr import LEVEL_GRID_POINTS, build_level_dr, level_grid
from wdrmpc.mpc._lp import TemplateLP, Triplets
from wdrmpc.mpc._model import HIGHS_OPTIONS, Stage2Model
from wdrmpc.mpc._phase import PhaseSpec, phase_voltages
from wdrmpc.mpc._phase_view import TreeSource
from wdrmpc.mpc._phasors import PhaseAngles, linear_phasors, nominal_angles
from wdrmpc.mpc._prepare import (
    Prepared,
    build_dr,
    build_spec,
    curtailable_pv,
    degradation_cost_per_mwh,
    feedback_margins,
    network_samples,
    prepare,
    run_stage1,
    select_voltage_rows,
    setpoint_limits,
)
from wdrmpc.mpc._result import PeriodResult, PeriodStatus, Violation
from wdrmpc.mpc._rows import MarginCap, ScreenedRows, constant_voltages, voltage_rows
from wdrmpc.mpc._spec import Curtailment, DGUnits, PlanBounds, Stage2Spec, cost_parts
from wdrmpc.mpc._taps import TapPlan, control_schedule, tap_plan

__all__ = [
    "Prepared",
    "TapPlan",
    "control_schedule",
    "tap_plan",
    "build_dr",
    "build_spec",
    "curtailable_pv",
    "degradation_cost_per_mwh",
    "feedback_margins",
    "network_samples",
    "prepare",
    "run_stage1",
    "select_voltage_rows",
    "setpoint_limits",
    "LEVEL_GRID_POINTS",
    "MarginCap",
    "build_level_dr",
    "level_grid",
    "Curtailment",
    "DGUnits",
    "DRTerms",
    "GridModel",
    "HIGHS_OPTIONS",
    "HIGHS_OPTIONS_PHASE",
    "PerSampleDR",
    "PhaseAngles",
    "PhaseGrid",
    "PhaseSpec",
    "PlanBounds",
    "PeriodResult",
    "PeriodStatus",
    "ProjectedDR",
    "Stage2Model",
    "Stage2Spec",
    "StepCols",
    "StepEntries",
    "TemplateLP",
    "Triplets",
    "TreeGrid",
    "TreeSource",
    "place_rows",
    "Violation",
    "ScreenedRows",
    "build_projected_dr",
    "per_sample_reformulation",
    "constant_voltages",
    "cost_parts",
    "linear_phasors",
    "nominal_angles",
    "phase_voltages",
    "voltage_rows",
]
