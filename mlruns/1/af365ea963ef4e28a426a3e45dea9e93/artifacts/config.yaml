noise: 0.05
samples: 256
seed: 0
trace: /tmp/pytest-of-root/pytest-10/test_mlflow_tracking_uri_overr0/trace
