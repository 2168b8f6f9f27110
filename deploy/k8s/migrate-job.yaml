# One-shot schema upgrade; run it before rolling out a new image (docs/deployment.md, "Upgrades").
# Migrations are forward-only and safe while the old version serves, so the old pods keep running.
#   kubectl delete job shelfscan-migrate --ignore-not-found
#   kubectl apply -f deploy/k8s/migrate-job.yaml
#   kubectl wait --for=condition=complete --timeout=10m job/shelfscan-migrate
apiVersion: batch/v1
kind: Job
metadata:
  name: shelfscan-migrate
  labels:
    app.kubernetes.io/name: shelfscan
    app.kubernetes.io/component: migrate
spec:
  backoffLimit: 3
  ttlSecondsAfterFinished: 86400
  template:
    metadata:
      labels:
        app.kubernetes.io/name: shelfscan
        app.kubernetes.io/component: migrate
    spec:
      restartPolicy: OnFailure
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: migrate
          image: shelfscan:0.1.0
          args: ["migrate"]
          envFrom:
            - configMapRef:
                name: shelfscan
            - secretRef:
                name: shelfscan-db
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          resources:
            requests: {cpu: 100m, memory: 256Mi}
            limits: {memory: 512Mi}
          volumeMounts:
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: tmp
          emptyDir: {}
