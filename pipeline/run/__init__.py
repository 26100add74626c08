"""Running a study: scenarios on an executor, resumable (``runner``), runs
again where a stored one fell short (``retry``), fits to published energies
(``calibrate``).
"""
