# The HTTP API. Readiness is /readyz (database reachable and schema at head), so a pod of a new
# image takes no traffic until the migration Job has run; liveness is /healthz (the process answers).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: shelfscan-api
  labels:
    app.kubernetes.io/name: shelfscan
    app.kubernetes.io/component: api
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: shelfscan
      app.kubernetes.io/component: api
  template:
    metadata:
      labels:
        app.kubernetes.io/name: shelfscan
        app.kubernetes.io/component: api
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8000"
        prometheus.io/path: /metrics
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: api
          image: shelfscan:0.1.0
          args: ["serve", "--host", "0.0.0.0", "--port", "8000"]
          ports:
            - {name: http, containerPort: 8000}
          envFrom:
            - configMapRef:
                name: shelfscan
            - secretRef:
                name: shelfscan-db
          env:
            - {name: SHELFSCAN_SERVE_WORKER, value: "false"}
            - {name: SHELFSCAN_UPLOAD_DIR, value: /var/lib/shelfscan/uploads}
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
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
            requests: {cpu: 250m, memory: 512Mi}
            limits: {memory: 2Gi}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}
            - {name: uploads, mountPath: /var/lib/shelfscan/uploads}
      volumes:
        - name: tmp
          emptyDir: {}
        # Uploads are spooled here while they are ingested: size it for the largest pass.
        - name: uploads
          emptyDir:
            sizeLimit: 8Gi
---
apiVersion: v1
kind: Service
metadata:
  name: shelfscan-api
  labels:
    app.kubernetes.io/name: shelfscan
    app.kubernetes.io/component: api
spec:
  selector:
    app.kubernetes.io/name: shelfscan
    app.kubernetes.io/component: api
  ports:
    - {name: http, port: 80, targetPort: http}
