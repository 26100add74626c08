"""Tools apart from the product: benchmarks (``bench``, ``scale``), the kernel
cache filled (``precompile``), study generators (``robustness``,
``open_data_library``). Each runs as ``python -m pipeline.tools.<name>``.
"""
