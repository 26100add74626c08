"""What a run leaves behind: the result tables (``tables``), their files
(``io``), the paper's findings measured (``findings``) and the figures and
report.md (``report``).
"""
