"""vfil: variable-frequency imitation learning (Masuya, Sakaino, Tsuji) in simulation and beyond."""

__version__ = "0.1.0"
