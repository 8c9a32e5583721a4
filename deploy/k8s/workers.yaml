# Workers as a Deployment: scale with `kubectl -n uop scale deployment/uop-worker --replicas=N`,
# mid-run too. Each worker labels with --threads threads, so its CPU request and limit are
# exactly that many cores (and the tests check that they agree).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: uop-worker
  namespace: uop
  labels:
    app.kubernetes.io/name: uop
    app.kubernetes.io/component: worker
spec:
  replicas: 4
  selector:
    matchLabels:
      app.kubernetes.io/name: uop
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: uop
        app.kubernetes.io/component: worker
    spec:
      # SIGTERM reaches uop as PID 1: the worker stops at the next object, releases its lease
      # and exits. One object takes seconds; 120 s leaves a wide margin before SIGKILL.
      terminationGracePeriodSeconds: 120
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
      containers:
        - name: worker
          image: uop-farm:0.1.0
          imagePullPolicy: IfNotPresent
          args:
            - worker
            - --coordinator=https://uop-coordinator.uop.svc:50051
            - --tls-ca=/etc/uop/tls/ca.crt
            - --threads=4
            - --scratch=/scratch
          env:
            - name: UOP_TOKEN
              valueFrom:
                secretKeyRef:
                  name: uop-token
                  key: token
            - name: UOP_WORKER_NAME
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
            - name: RUST_LOG
              value: info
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
          resources:
            # cpu = --threads. Memory: a 2-thread worker peaked at 35 MB RSS on the pybullet
            # meshes; large meshes need more, hence the margin.
            requests:
              cpu: "4"
              memory: 1Gi
            limits:
              cpu: "4"
              memory: 2Gi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            - name: scratch
              mountPath: /scratch
            - name: tls
              mountPath: /etc/uop/tls
              readOnly: true
      volumes:
        - name: scratch
          emptyDir:
            sizeLimit: 10Gi
        - name: tls
          secret:
            secretName: uop-ca
