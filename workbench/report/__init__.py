"""The paper's figures and tables, from what MLflow holds."""

MAIN_FIGURE = "main"
"""The name of a profile's main grid (tasks x methods x seeds) among its figures."""
