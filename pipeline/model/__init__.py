"""The model: a scenario in SI (``case``), its run (``simulation``), its energy
terms (``energy``), the baseline driver (``baseline``) and passing points'
windows (``passing``).

It knows the schema (:mod:`pipeline.config`) and the kernels, nothing of the
study loader, the runner or the outputs.
"""
