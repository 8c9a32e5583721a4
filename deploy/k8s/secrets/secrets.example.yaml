# The Secrets the farm reads, with placeholder values: the shape to copy, not values to use.
# deploy/README.md shows how to create them from real files with `kubectl create secret`.
# This folder is not applied by `kubectl apply -f deploy/k8s/`.
apiVersion: v1
kind: Secret
metadata:
  name: uop-token
  namespace: uop
type: Opaque
stringData:
  # Shared token every worker presents (Authorization: Bearer ...).
  token: replace-me-with-a-long-random-token
---
# The coordinator's server certificate and key; ca.crt is optional here (cert-manager adds it).
apiVersion: v1
kind: Secret
metadata:
  name: uop-coordinator-tls
  namespace: uop
type: kubernetes.io/tls
stringData:
  tls.crt: |
    -----BEGIN CERTIFICATE-----
    replace with the PEM certificate for uop-coordinator.uop.svc
    -----END CERTIFICATE-----
  tls.key: |
    -----BEGIN PRIVATE KEY-----
    replace with its PEM private key
    -----END PRIVATE KEY-----
---
# The CA that signed the coordinator's certificate: all a worker needs to trust it.
apiVersion: v1
kind: Secret
metadata:
  name: uop-ca
  namespace: uop
type: Opaque
stringData:
  ca.crt: |
    -----BEGIN CERTIFICATE-----
    replace with the PEM CA certificate
    -----END CERTIFICATE-----
---
# Credentials of the S3-compatible bucket, as the usual AWS_* variables.
apiVersion: v1
kind: Secret
metadata:
  name: uop-s3
  namespace: uop
type: Opaque
stringData:
  AWS_ACCESS_KEY_ID: replace-me
  AWS_SECRET_ACCESS_KEY: replace-me
