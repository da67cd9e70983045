# The stateless API pool (deployment.yaml). gRPC load balancing through a
# ClusterIP is per connection: a long-lived gRPC client sticks to one pod.
# Clients that need per-request balancing use the headless Service below
# (`dns:///unrealnet-headless.unrealnet.svc.cluster.local:50051` with
# round_robin) or a mesh / L7 proxy.
apiVersion: v1
kind: Service
metadata:
  name: unrealnet
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: api
    app.kubernetes.io/part-of: unrealnet
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: api
  ports:
    - name: http
      port: 8080
      targetPort: http
      protocol: TCP
      appProtocol: http
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
---
apiVersion: v1
kind: Service
metadata:
  name: unrealnet-headless
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: api
    app.kubernetes.io/part-of: unrealnet
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: api
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: kubernetes.io/h2c
