# kubectl apply -k deploy/k8s     (or: kubectl kustomize deploy/k8s)
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
namespace: unrealnet
resources:
  - namespace.yaml
  - configmap.yaml
  # example tokens (all-zero hashes: nobody gets in until replaced)
  - secret.example.yaml
  - zenohd.yaml
  - deployment.yaml
  - service.yaml
  - hpa.yaml
  - fleet.yaml
# Point this at the image you pushed (docker build -f deploy/Dockerfile ...).
images:
  - name: unrealnet
    newName: unrealnet
    newTag: 0.1.0
