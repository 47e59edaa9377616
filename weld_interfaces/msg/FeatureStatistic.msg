# One groove feature aggregated along a seam scan (SI units: m or rad,
# as named by the field that holds it).
float64 value     # robust mean after interquartile-range rejection
float64 spread    # standard deviation of the kept samples
uint32 samples    # samples kept
uint32 rejected   # samples rejected as outliers
