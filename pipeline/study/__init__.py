"""A study file in, validated scenarios out: reading and merging the file
(``loading``), expanding its sweeps (``sweep``), and its JSON Schema for
editors (``json_schema``).

It sits on the schema, the importers and the model.
"""
