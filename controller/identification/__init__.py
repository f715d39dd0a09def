"""System identification of a servo axis with friction: the programme (experiments as control laws, pure)
and the fits from the measured traces (pure numpy/scipy, in the ``fit_*`` modules).

The experiments follow the literature: the Stribeck curve from a slow velocity staircase, break-away
from force ramps at several rates, pre-sliding stiffness from small forces (Canudas de Wit, Olsson,
Åström & Lischinsky 1995, "A new model for control of systems with friction", IEEE TAC 40(3);
Olsson, Åström, Canudas de Wit, Gäfvert & Lischinsky 1998, "Friction models and friction compensation",
European Journal of Control 4; Armstrong-Hélouvry, Dupont & Canudas de Wit 1994, "A survey of models,
analysis tools and compensation methods for the control of machines with friction", Automatica 30(7)).
"""
