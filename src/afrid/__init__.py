"""afrid: air-fuel-ratio dynamics identified as a network of local linear ARX models.

The method is that of Poloni, Johansen and Rohal-Ilkiv, *Modeling of Air-Fuel Ratio Dynamics
of Gasoline Combustion Engine with ARX Network*. Importing the package is cheap: the heavy
modules (numpy, pandas, numba, matplotlib) load only when a stage needs them.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
