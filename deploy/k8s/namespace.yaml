# The farm's own namespace; every other manifest here names it.
apiVersion: v1
kind: Namespace
metadata:
  name: uop
  labels:
    app.kubernetes.io/part-of: uop-farm
