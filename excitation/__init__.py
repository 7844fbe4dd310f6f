"""Excitation-trajectory design (``ident design``): :mod:`excitation.design` (settings, designer,
results), :mod:`excitation.problem` (the grid problem and its derivatives),
:mod:`excitation.solver` (IPOPT), :mod:`excitation.collision` (collision pairs screened before
solving), :mod:`ident.dynamics.kinematics`, :mod:`excitation.environment`, :mod:`excitation.files`,
:mod:`excitation.plots`."""
