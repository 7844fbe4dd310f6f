"""Machinery of the computation, not of the robot: generated and compiled C (:mod:`.codegen`,
:mod:`.compiled`, :mod:`.batch_newton`), thread pools (:mod:`.threads`), worker processes and
their environment (:mod:`.processes`, :mod:`.environ`, :mod:`.worker_guard`), resource limits
(:mod:`.limits`)."""
