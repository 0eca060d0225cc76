"""The joint-space learning controller every joint-space system shares (ROS-free).

PD feedback plus a learned feedforward (Kuc, Nam, Lee 1991) for any number of joints, with its
gains and their parameter rows, the update laws (``kuc``, ``norm_optimal``, ``pd_q``), the trial
records and figures, the per-iteration memory, the convergence conditions and the in-process
trial runners. ``kuc1991`` (the paper's PUMA 560), ``arm`` (any URDF) and ``spacearm`` (its ILC
controller) use these, and no system's folder holds a copy.
"""

from ilc_ros.core.joint_space.batch import run_trial, run_trials
from ilc_ros.core.joint_space.controller import JointLearningController, kuc_update, TrialRecord
from ilc_ros.core.joint_space.gains import GAIN_NAMES, gain_rows, gain_vector, JointGains
from ilc_ros.core.joint_space.laws import (BackgroundLaw, ConvergenceCheck, ConvergenceOutcome,
                                           law_figures, LAW_PARAMS, law_rows, LAWS, LawSettings,
                                           scaled_model)
from ilc_ros.core.joint_space.memory import LearningMemory, load_memory, save_memory
from ilc_ros.core.joint_space.metrics import METRIC_NAMES, record_metrics, trial_metrics

__all__ = [
    'BackgroundLaw', 'ConvergenceCheck', 'ConvergenceOutcome', 'GAIN_NAMES', 'JointGains',
    'JointLearningController', 'LAW_PARAMS', 'LAWS', 'LawSettings', 'LearningMemory',
    'METRIC_NAMES', 'TrialRecord', 'gain_rows', 'gain_vector', 'kuc_update', 'law_figures',
    'law_rows', 'load_memory', 'record_metrics', 'run_trial', 'run_trials', 'save_memory',
    'scaled_model', 'trial_metrics',
]
