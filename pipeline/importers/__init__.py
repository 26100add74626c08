"""Importers: other formats read into a study's keys (TTOBench JSON, line CSV tables).

They know only the schema (:mod:`pipeline.config`), so the study loader can call them.
"""
