# Settings every shelfscan pod reads (SHELFSCAN_* environment variables; see docs/deployment.md).
# The database URL, which holds a password, is in the Secret (secret.example.yaml).
apiVersion: v1
kind: ConfigMap
metadata:
  name: shelfscan
  labels:
    app.kubernetes.io/name: shelfscan
data:
  SHELFSCAN_LOG_LEVEL: "INFO"
  SHELFSCAN_AUTO_LOCALIZE_PLUGINS: '["auto"]'
  # Raw reads of passes older than this are dropped by the nightly CronJob.
  SHELFSCAN_READS_RETENTION: "30d"
  # The nightly report runs as the CronJob below, so the workers do not schedule it themselves.
  SHELFSCAN_REPORT_DIR: "/var/lib/shelfscan/reports"
