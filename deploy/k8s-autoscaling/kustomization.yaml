# The base manifests (../k8s) with the worker Deployment scaled on the job queue's depth by KEDA:
#   kubectl apply -k deploy/k8s-autoscaling     (KEDA 2.x installed, Prometheus scraping the pods)
# Without KEDA, an HPA on the same metric through prometheus-adapter: replace
# worker-scaledobject.yaml below by worker-hpa.yaml (the two must not run together: KEDA makes an
# HPA of its own). Sizing behind the numbers: docs/scaling.md.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../k8s
  - worker-scaledobject.yaml
patches:
  # the autoscaler owns the replica count: without this, every `kubectl apply` would reset it to 2
  - target: {kind: Deployment, name: shelfscan-worker}
    patch: |-
      - op: remove
        path: /spec/replicas
      # a worker is one busy thread: a whole core each, so the scheduler packs one per core and
      # the workers' count is the cores localizing (docs/scaling.md sizes them in cores)
      - op: replace
        path: /spec/template/spec/containers/0/resources/requests/cpu
        value: "1"
