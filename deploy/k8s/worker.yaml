# Job workers: scale with "kubectl scale deployment/shelfscan-worker --replicas=N"; they share the
# queue in PostgreSQL. A worker that is stopped hands its job back when its lease runs out.
# Each pod runs the worker inside `shelfscan serve --worker`, so that it answers /readyz and
# /healthz for its probes and /metrics with its job durations and failures. The Service selects
# only the API pods, so no client traffic reaches these.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: shelfscan-worker
  labels:
    app.kubernetes.io/name: shelfscan
    app.kubernetes.io/component: worker
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: shelfscan
      app.kubernetes.io/component: worker
  template:
    metadata:
      labels:
        app.kubernetes.io/name: shelfscan
        app.kubernetes.io/component: worker
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 90
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: worker
          image: shelfscan:0.1.0
          args: ["serve", "--worker", "--host", "0.0.0.0", "--port", "8000"]
          envFrom:
            - configMapRef:
                name: shelfscan
            - secretRef:
                name: shelfscan-db
          ports:
            - {name: http, containerPort: 8000}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            initialDelaySeconds: 10
            periodSeconds: 15
            timeoutSeconds: 5
            failureThreshold: 4
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          resources:
            requests: {cpu: 500m, memory: 1Gi}
            limits: {memory: 4Gi}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: tmp
          emptyDir: {}
