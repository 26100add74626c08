"""A study file in, validated scenarios out: reading and merging the file
(``loading``) and expanding its sweeps (``sweep``).

It sits on the schema, the importers and the model.
"""
