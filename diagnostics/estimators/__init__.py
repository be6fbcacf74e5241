"""Modal identification methods behind one interface (base.ModalEstimator), by name.

The registry holds them by name. A new method is one file here and one ``register`` line
below.
"""
from diagnostics.estimators.base import (Band, EstimatorSettings, InputChannels,
                                         ModalEstimator, SpectraLayout)
from diagnostics.estimators.lscf import LscfEstimator
from diagnostics.estimators.registry import (AUTO, method_names, needs_input, register,
                                             resolve_method, unregister)
from diagnostics.estimators.ssi_cov import SsiCovEstimator

register(LscfEstimator)
register(SsiCovEstimator)

__all__ = ['AUTO', 'Band', 'EstimatorSettings', 'InputChannels', 'LscfEstimator',
           'ModalEstimator', 'SpectraLayout', 'SsiCovEstimator', 'method_names',
           'needs_input', 'register', 'resolve_method', 'unregister']
