# Job workers: scale with "kubectl scale deployment/shelfscan-worker --replicas=N"; they share the
# queue in PostgreSQL. A worker that is stopped hands its job back when its lease runs out.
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
          args: ["worker"]
          envFrom:
            - configMapRef:
                name: shelfscan
            - secretRef:
                name: shelfscan-db
          # Workers serve no HTTP (no /readyz or /healthz of their own): readiness runs the same
          # check as the API's /readyz, database reachable and schema at head, in the container.
          # No liveness probe: a worker whose database is away waits and carries on by itself,
          # and one whose process dies is restarted by Kubernetes anyway.
          readinessProbe:
            exec:
              command:
                - python
                - -c
                - |
                  from shelfscan.config import get_settings
                  from shelfscan.db.engine import create
                  from shelfscan.db.migrate import current_revision, head_revision
                  engine = create(get_settings().database_url)
                  raise SystemExit(0 if current_revision(engine) == head_revision() else 1)
            periodSeconds: 30
            timeoutSeconds: 20
            failureThreshold: 3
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
