# KEDA scales the workers on the queue depth the API already exports (docs/operations.md,
# metrics): shelfscan_jobs{state="queued"|"running"}, read from the jobs table at scrape time, so
# every pod reports the whole queue and max() picks one copy of it. A worker runs one job at a
# time, so the target is one job per worker: a night's localization queues one shard per aisle
# and the workers grow towards the shard count, up to maxReplicaCount.
# maxReplicaCount: docs/scaling.md (a 500,000-item site, 10^8 reads a night, is 18.6 core-hours
# of localization at the measured CPU per read: 40 workers of one core clear a whole night queued
# at once in about 30 minutes; keeping up as passes arrive over the night takes about 4).
# Scaling down: a worker that gets SIGTERM finishes the job in hand (terminationGracePeriodSeconds
# in worker.yaml); one killed before it is done hands the job back when its lease runs out.
apiVersion: keda.sh/v1alpha1
kind: ScaledObject
metadata:
  name: shelfscan-worker
  labels:
    app.kubernetes.io/name: shelfscan
    app.kubernetes.io/component: worker
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: shelfscan-worker
  # one worker always up: an upload's localization starts without waiting for a pod to schedule
  minReplicaCount: 1
  maxReplicaCount: 40
  pollingInterval: 15
  # after the queue empties, keep the workers 5 minutes (a night's uploads come in bursts)
  cooldownPeriod: 300
  advanced:
    horizontalPodAutoscalerConfig:
      behavior:
        scaleDown:
          stabilizationWindowSeconds: 300
          policies:
            - {type: Percent, value: 50, periodSeconds: 60}
  triggers:
    - type: prometheus
      metadata:
        # your Prometheus; it scrapes the pods by their prometheus.io/* annotations
        serverAddress: http://prometheus-server.monitoring.svc:9090
        query: max(shelfscan_jobs{state="queued"}) + max(shelfscan_jobs{state="running"})
        threshold: "1"
        # below this the trigger counts as inactive (minReplicaCount applies)
        activationThreshold: "0"
