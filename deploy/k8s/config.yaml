# What the run labels with, and where its shards go. Edit before `kubectl apply`; a coordinator
# restarted on the same job state with other parameters refuses to start (the job would mix
# labels), so a new parameter set is a new run: a new --out prefix and a new state volume.
apiVersion: v1
kind: ConfigMap
metadata:
  name: uop-config
  namespace: uop
  labels:
    app.kubernetes.io/part-of: uop-farm
data:
  # Labelling parameters (see the root README's parameter table); unknown keys are an error.
  params.toml: |
    seed = 0
    target_size = 0.2
    density = 500.0
    tilt_deg = 10.0
    surface_points = 10000
  # S3-compatible object store for the shards; credentials live in the uop-s3 Secret.
  AWS_REGION: us-east-1
  AWS_ENDPOINT_URL: https://s3.us-east-1.amazonaws.com
