# Scales the stateless API pool only (deployment.yaml: Zenoh off, no robot
# state). The fleet Deployments (fleet.yaml) are NOT autoscaled: a second
# replica with the same zenoh.robots expression would ingest the same robots
# twice and publish two competing cost maps. See deploy/README.md.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: unrealnet
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: api
    app.kubernetes.io/part-of: unrealnet
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: unrealnet
  minReplicas: 2
  maxReplicas: 8
  metrics:
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          # Of the 1-core request: scale out before a pod reaches its 2-core limit.
          averageUtilization: 70
  behavior:
    scaleUp:
      stabilizationWindowSeconds: 30
      policies:
        - type: Pods
          value: 2
          periodSeconds: 60
    scaleDown:
      stabilizationWindowSeconds: 300
      policies:
        - type: Pods
          value: 1
          periodSeconds: 120
