# The zenohd router: robots, planners and the unrealnet fleet replicas are
# its Zenoh clients (tcp/zenohd:7447 in this namespace,
# tcp/zenohd.unrealnet.svc.cluster.local:7447 from elsewhere in the
# cluster). One router: every client meets in it, so no scouting is needed.
# Robots outside the cluster need a route to it: change the Service type to
# LoadBalancer (or NodePort), or run a zenohd on the robots' network that
# connects to this one (routers mesh over `connect`).
#
# router.json5 below is a copy of deploy/zenoh/router.json5
# (`python deploy/validate.py` checks they match).
apiVersion: v1
kind: ConfigMap
metadata:
  name: zenohd-config
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: zenohd
    app.kubernetes.io/part-of: unrealnet
data:
  router.json5: |
    // zenohd router for unrealnet (docker-compose and Kubernetes mount this file
    // and start `zenohd -c <this file>`).
    //
    // Robots, planners and the unrealnet replicas connect to it as Zenoh
    // clients on tcp/<router>:7447; it routes each robot's
    // unrealnet/robots/{robot}/{cloud,pose} to the replica whose
    // zenoh.robots expression matches {robot}, and the published cost maps and
    // unrealnet/query/costmap queries back.
    {
      mode: "router",

      listen: {
        // Every interface of the container; 7447 is Zenoh's usual port.
        endpoints: ["tcp/0.0.0.0:7447"],
      },

      scouting: {
        // No multicast discovery: containers and pods find the router by its
        // service name (tcp/zenohd:7447), and multicast rarely crosses
        // container networks anyway.
        multicast: { enabled: false },
      },

      // The admin space (@/...) is readable for debugging (e.g.
      // `z_get -s '@/**'`), never writable from the network.
      adminspace: {
        enabled: true,
        permissions: { read: true, write: false },
      },
    }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: zenohd
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: zenohd
    app.kubernetes.io/component: router
    app.kubernetes.io/part-of: unrealnet
spec:
  # One router. A second replica behind the same Service would split the
  # clients between two routers that do not know each other.
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: zenohd
  strategy:
    type: Recreate
  template:
    metadata:
      labels:
        app.kubernetes.io/name: zenohd
        app.kubernetes.io/component: router
        app.kubernetes.io/part-of: unrealnet
    spec:
      automountServiceAccountToken: false
      enableServiceLinks: false
      # Untested assumption: zenohd (a static binary binding 7447, no storage
      # plugins) runs as any non-root uid on a read-only root file system.
      # Drop runAsUser/runAsNonRoot/readOnlyRootFilesystem if it refuses.
      securityContext:
        runAsNonRoot: true
        runAsUser: 65532
        runAsGroup: 65532
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: zenohd
          image: eclipse/zenoh:1.10.2
          imagePullPolicy: IfNotPresent
          # The image's entrypoint runs `zenohd "$@"`.
          args: ["-c", "/etc/zenoh/router.json5"]
          env:
            - name: RUST_LOG
              value: info
          ports:
            - name: zenoh
              containerPort: 7447
              protocol: TCP
          readinessProbe:
            tcpSocket:
              port: zenoh
            periodSeconds: 5
          livenessProbe:
            tcpSocket:
              port: zenoh
            periodSeconds: 10
            failureThreshold: 3
          resources:
            requests:
              cpu: 250m
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/zenoh
              readOnly: true
      volumes:
        - name: config
          configMap:
            name: zenohd-config
---
apiVersion: v1
kind: Service
metadata:
  name: zenohd
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: zenohd
    app.kubernetes.io/component: router
    app.kubernetes.io/part-of: unrealnet
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: zenohd
  ports:
    - name: zenoh
      port: 7447
      targetPort: zenoh
      protocol: TCP
