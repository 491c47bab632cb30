epochs: 1
fail: false
lr: 0.1
pause: 0.0
trace: /tmp/pytest-of-root/pytest-10/test_mlflow_tracking_uri_overr0/trace
