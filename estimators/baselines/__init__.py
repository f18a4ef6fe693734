"""Literature baselines, with the interface of the paper's estimators (`estimators.base`).

- `GradientDelay` (``gradient``): eqs. (15)-(16), the normalised-gradient single input-delay
  estimator of the paper's reference [7].
- `AdaptiveIdentifier` (``adaptive_identifier``): eqs. (12)-(13), the adaptive identifier of
  reference [38] for unknown matrix entries with known delays.
- `MultiDelay` (``multi_delay``): eq. (14), fictitious delays on a grid (reference [24]).
- `LeastSquares` (``least_squares``): a windowed prediction-error fit over a delay grid with a
  local Gauss-Newton refinement: the offline-quality reference.
- `CrossCorrelation` (``cross_correlation``): an input delay from the peak of the correlation
  of u with the reconstructed delayed input, interpolated below the sample.
"""

from .adaptive_identifier import AdaptiveIdentifier
from .cross_correlation import CrossCorrelation
from .gradient import GradientDelay
from .least_squares import LeastSquares
from .multi_delay import MultiDelay

__all__ = ["AdaptiveIdentifier", "CrossCorrelation", "GradientDelay", "LeastSquares", "MultiDelay"]
