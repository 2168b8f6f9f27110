# The same scaling without KEDA: an autoscaling/v2 HPA on an External metric served by
# prometheus-adapter, with this rule in the adapter's config (external rules):
#
#   externalRules:
#     - seriesQuery: 'shelfscan_jobs{state!=""}'
#       metricsQuery: 'max(<<.Series>>{<<.LabelMatchers>>}) by (state)'
#       resources: {namespaced: false}
#       name: {as: shelfscan_jobs}
#
# The HPA sums the states it selects (queued and running) and aims at one job per worker, as
# worker-scaledobject.yaml does. Use it instead of the ScaledObject (kustomization.yaml), never
# beside it.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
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
  minReplicas: 1
  maxReplicas: 40
  metrics:
    - type: External
      external:
        metric:
          name: shelfscan_jobs
          selector:
            matchExpressions:
              - {key: state, operator: In, values: [queued, running]}
        target:
          type: AverageValue
          averageValue: "1"
  behavior:
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - {type: Percent, value: 50, periodSeconds: 60}
