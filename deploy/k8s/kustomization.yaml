# kubectl apply -k deploy/k8s   (after creating the Secret from secret.example.yaml)
# Set the image for your registry with:  kustomize edit set image shelfscan=REGISTRY/shelfscan:TAG
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - configmap.yaml
  - migrate-job.yaml
  - api.yaml
  - worker.yaml
  - nightly-cronjob.yaml
