# The coordinator: one replica (it owns the job state), a persistent volume for that state, and
# a Service for gRPC and metrics. The gRPC port is TLS; probes use the plain-text health-only
# port, since Kubernetes' native gRPC probes cannot speak TLS.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: uop-meshes
  namespace: uop
  labels:
    app.kubernetes.io/part-of: uop-farm
spec:
  # The mesh catalog; fill it before the run (see deploy/README.md). Workers fetch meshes
  # from the coordinator over gRPC, so only the coordinator mounts it.
  accessModes: [ReadWriteOnce]
  resources:
    requests:
      storage: 20Gi
---
apiVersion: v1
kind: Service
metadata:
  name: uop-coordinator
  namespace: uop
  labels:
    app.kubernetes.io/name: uop
    app.kubernetes.io/component: coordinator
  annotations:
    prometheus.io/scrape: "true"
    prometheus.io/port: "9090"
    prometheus.io/path: /metrics
spec:
  selector:
    app.kubernetes.io/name: uop
    app.kubernetes.io/component: coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
    - name: metrics
      port: 9090
      targetPort: metrics
---
# Governing Service of the StatefulSet (stable pod DNS name).
apiVersion: v1
kind: Service
metadata:
  name: uop-coordinator-headless
  namespace: uop
  labels:
    app.kubernetes.io/name: uop
    app.kubernetes.io/component: coordinator
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: uop
    app.kubernetes.io/component: coordinator
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: uop-coordinator
  namespace: uop
  labels:
    app.kubernetes.io/name: uop
    app.kubernetes.io/component: coordinator
spec:
  serviceName: uop-coordinator-headless
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: uop
      app.kubernetes.io/component: coordinator
  template:
    metadata:
      labels:
        app.kubernetes.io/name: uop
        app.kubernetes.io/component: coordinator
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9090"
        prometheus.io/path: /metrics
    spec:
      # Every state change is a committed redb transaction, so a stop loses nothing; the
      # grace only lets in-flight calls finish.
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: coordinator
          image: uop-farm:0.1.0
          imagePullPolicy: IfNotPresent
          args:
            - coordinator
            - --meshes=/data/meshes
            - --out=s3://uop-dataset/run-1
            - --state=/var/lib/uop/uop-job.redb
            - --params=/etc/uop/config/params.toml
            - --shard-size=64
            - --lease-secs=60
            - --listen=0.0.0.0:50051
            - --metrics-listen=0.0.0.0:9090
            - --health-listen=0.0.0.0:8081
            - --tls-cert=/etc/uop/tls/tls.crt
            - --tls-key=/etc/uop/tls/tls.key
          env:
            - name: UOP_TOKEN
              valueFrom:
                secretKeyRef:
                  name: uop-token
                  key: token
            - name: RUST_LOG
              value: info
            # The workers write to the bucket; the coordinator checks each committed shard
            # there (a HEAD: size and ETag) and writes the manifest.
            - name: AWS_REGION
              valueFrom:
                configMapKeyRef:
                  name: uop-config
                  key: AWS_REGION
            - name: AWS_ENDPOINT_URL
              valueFrom:
                configMapKeyRef:
                  name: uop-config
                  key: AWS_ENDPOINT_URL
          envFrom:
            # AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY
            - secretRef:
                name: uop-s3
          ports:
            - name: grpc
              containerPort: 50051
            - name: metrics
              containerPort: 9090
            - name: health
              containerPort: 8081
          # The catalog scan runs before the listeners open: up to 5 minutes for large ones.
          startupProbe:
            grpc:
              port: 8081
            periodSeconds: 5
            failureThreshold: 60
          readinessProbe:
            grpc:
              port: 8081
              service: uop.farm.v1.Farm
            periodSeconds: 10
          livenessProbe:
            grpc:
              port: 8081
            periodSeconds: 20
            failureThreshold: 3
          resources:
            requests:
              cpu: 500m
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            - name: state
              mountPath: /var/lib/uop
            - name: meshes
              mountPath: /data/meshes
              readOnly: true
            - name: config
              mountPath: /etc/uop/config
              readOnly: true
            - name: tls
              mountPath: /etc/uop/tls
              readOnly: true
      volumes:
        - name: meshes
          persistentVolumeClaim:
            claimName: uop-meshes
            readOnly: true
        - name: config
          configMap:
            name: uop-config
            items:
              - key: params.toml
                path: params.toml
        - name: tls
          secret:
            secretName: uop-coordinator-tls
  volumeClaimTemplates:
    - metadata:
        name: state
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests:
            storage: 1Gi
