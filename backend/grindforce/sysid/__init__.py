"""System identification of the cell (thesis sections 3-5): pure numpy/scipy/pydantic, no I/O.

* :mod:`.excitation`: random, sine (table 2) and eq. 24 compliance inputs.
* :mod:`.experiment`: open-loop experiments on the simulated plant (send u_k, then sample z_k).
* :mod:`.spectra`: H and C by averaged modified periodograms (eq. 17-23), acceleration to displacement.
* :mod:`.sine`: single-frequency response by the Fourier series (eq. 2-9).
* :mod:`.fits`: delay (table 3), roll-off (section 4.1), compliance (eq. 25) fits.
* :mod:`.analysis`, :mod:`.study`: whole studies and their serialisable results.
"""

from ._checks import SysidError
from .analysis import ComplianceAnalysis, FrfAnalysis, analyse_compliance, analyse_frf
from .excitation import RaisedCosineExcitation, RandomExcitation, SineExcitation, compliance_inputs, table2_sines
from .experiment import ExperimentRecord, ExperimentSpec, run_experiment
from .fits import (
    TABLE3_MODELS,
    BranchFit,
    ComplianceFit,
    DelayFit,
    RollOff,
    fit_compliance,
    fit_delay,
    fit_delay_points,
    roll_off,
)
from .sine import SineResponse, fourier_coefficients, sine_response
from .spectra import (
    FrequencyResponse,
    acceleration_to_displacement,
    display_phase,
    frequency_response,
    thesis_spectra,
)
from .study import ComplianceStudySpec, FrfStudySpec, run_compliance_study, run_frf_study

__all__ = [
    "SysidError", "ComplianceAnalysis", "FrfAnalysis", "analyse_compliance", "analyse_frf",
    "RaisedCosineExcitation", "RandomExcitation", "SineExcitation", "compliance_inputs", "table2_sines",
    "ExperimentRecord", "ExperimentSpec", "run_experiment", "TABLE3_MODELS", "BranchFit", "ComplianceFit",
    "DelayFit", "RollOff", "fit_compliance", "fit_delay", "fit_delay_points", "roll_off", "SineResponse",
    "fourier_coefficients", "sine_response", "FrequencyResponse", "acceleration_to_displacement",
    "display_phase", "frequency_response", "thesis_spectra", "ComplianceStudySpec", "FrfStudySpec",
    "run_compliance_study", "run_frf_study",
]
