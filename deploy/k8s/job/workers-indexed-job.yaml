# Workers as an Indexed Job, instead of deploy/k8s/workers.yaml: N pods, each labels until the
# coordinator says every shard is done and then exits 0, so the Job completes with the run.
# A pod that fails (node lost, out of memory) is retried for its index; its lease expires or
# was released, and another worker or the retry takes the shard.
apiVersion: batch/v1
kind: Job
metadata:
  name: uop-worker-job
  namespace: uop
  labels:
    app.kubernetes.io/name: uop
    app.kubernetes.io/component: worker
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  maxFailedIndexes: 8
  template:
    metadata:
      labels:
        app.kubernetes.io/name: uop
        app.kubernetes.io/component: worker
    spec:
      restartPolicy: Never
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
            # The pod name carries the completion index (uop-worker-job-<index>-<suffix>).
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
