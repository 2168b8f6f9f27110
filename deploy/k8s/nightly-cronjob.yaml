# The nightly report (misplaced items) and raw-read retention, once a day after the robots' night.
apiVersion: batch/v1
kind: CronJob
metadata:
  name: shelfscan-nightly
  labels:
    app.kubernetes.io/name: shelfscan
    app.kubernetes.io/component: nightly
spec:
  schedule: "30 5 * * *"
  timeZone: "Etc/UTC"
  concurrencyPolicy: Forbid
  startingDeadlineSeconds: 3600
  successfulJobsHistoryLimit: 3
  failedJobsHistoryLimit: 3
  jobTemplate:
    spec:
      backoffLimit: 2
      template:
        metadata:
          labels:
            app.kubernetes.io/name: shelfscan
            app.kubernetes.io/component: nightly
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
            - name: nightly
              image: shelfscan:0.1.0
              args: ["nightly"]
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
                requests: {cpu: 250m, memory: 512Mi}
                limits: {memory: 2Gi}
              volumeMounts:
                - {name: tmp, mountPath: /tmp}
                - {name: reports, mountPath: /var/lib/shelfscan/reports}
          volumes:
            - name: tmp
              emptyDir: {}
            # Replace with a PersistentVolumeClaim to keep the report files, or rely on the
            # webhook (SHELFSCAN_REPORT_WEBHOOK_URL) and the API's report endpoints.
            - name: reports
              emptyDir: {}
