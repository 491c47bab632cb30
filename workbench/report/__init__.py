"""The paper's figures and tables, from what MLflow holds."""
