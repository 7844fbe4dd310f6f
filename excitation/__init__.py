"""Excitation-trajectory design (``ident design``): :mod:`excitation.design` (the designer),
:mod:`excitation.settings` (what is asked), :mod:`excitation.results` (what is returned),
:mod:`excitation.problem` (the grid problem and its derivatives), :mod:`excitation.objective`
(the criterion of the stacked base regressor), :mod:`excitation.loops` (closed chains on the
grid), :mod:`excitation.task_space` (``--space platform``: a platform's multisine, inverse
kinematics at the grid points), :mod:`excitation.starts` (where the starts begin), :mod:`excitation.solver` (IPOPT), :mod:`excitation.tightening` (limits tightened after
the fine-grid check), :mod:`excitation.collision` (collision pairs screened before solving),
:mod:`excitation.environment` (obstacle and limit files), :mod:`excitation.files`
(``design.json`` and the trajectory CSV), :mod:`excitation.plots`; the kinematics come from
:mod:`ident.dynamics.kinematics`."""
