"""runcurve's study pipeline: schema, model, runs, tables and reports."""
