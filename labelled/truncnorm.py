"""The truncated normal's math for labelled data: the same functions as siwnet.runtime.truncnorm.

The formulas live in the runtime, which fuses intervals along a drive with them; the
evaluation, the training loss and the exported interval layer take them from there too.
"""

from siwnet.runtime.truncnorm import (  # noqa: F401  (re-exported)
    LOWER,
    NUMPY,
    SIGMA_FLOOR,
    UPPER,
    cdf,
    crps,
    hdi,
    interval_score,
    log_likelihood,
    normal_cdf,
    normal_pdf,
    normal_quantile,
    quantile,
)
