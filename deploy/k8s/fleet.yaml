# The fleet split: per-robot ingestion, fused maps and published cost maps.
#
# Each group is ONE replica (replicas: 1, strategy Recreate) that serves the
# robots whose id matches its zenoh.robots key expression
# (UNREALNET_ZENOH_ROBOTS): fleet-a-* and fleet-b-*. All groups are Zenoh
# clients of the zenohd router (zenohd.yaml); robots connect to the same
# router and publish unrealnet/robots/<robot-id>/{cloud,pose}, so the router
# delivers each robot's data to exactly the group whose expression matches.
# A robot whose id matches no group is served by nobody.
#
# Do not scale a group above 1 and do not put an HPA on it: two replicas
# with the same expression ingest the same robots twice and publish two
# cost maps. To spread a fleet further, add a group with a narrower,
# disjoint expression (e.g. fleet-a-0* and fleet-a-1* instead of fleet-a-*).
# Recreate (not RollingUpdate) keeps an update from running old and new
# replica side by side; the price is a gap of a few seconds per update.
#
# Each group has its own Service for the per-robot HTTP/gRPC reads
# (GET /v1/robots/<id>/costmap, GetFusedMap, SubscribeCostMaps, web view).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: unrealnet-fleet-a
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-a
    app.kubernetes.io/part-of: unrealnet
spec:
  replicas: 1
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: unrealnet
      app.kubernetes.io/component: fleet
      app.kubernetes.io/instance: fleet-a
  strategy:
    type: Recreate
  template:
    metadata:
      labels:
        app.kubernetes.io/name: unrealnet
        app.kubernetes.io/component: fleet
        app.kubernetes.io/instance: fleet-a
        app.kubernetes.io/part-of: unrealnet
    spec:
      automountServiceAccountToken: false
      enableServiceLinks: false
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: unrealnet
          image: unrealnet:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["serve", "--config", "/etc/unrealnet/unrealnet.toml"]
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
            # server.health_addr: /healthz, /readyz, /metrics, plain HTTP
            - name: health
              containerPort: 8081
              protocol: TCP
          env:
            # A Zenoh client of the router, serving fleet-a-* only.
            - name: UNREALNET_ZENOH_ENABLED
              value: "true"
            - name: UNREALNET_ZENOH_MODE
              value: client
            - name: UNREALNET_ZENOH_CONNECT
              value: tcp/zenohd:7447
            # Clear the config file's peer listen endpoint.
            - name: UNREALNET_ZENOH_LISTEN
              value: ""
            # no listener: the router is the door (unrealnet.toml's
            # standalone login listener is not used)
            - name: UNREALNET_ZENOH_CONFIG_FILE
              value: ""
            # `*` inside the chunk is sent to Zenoh as `$*` (config.rs,
            # ZenohConfig::robots_key_expr): fleet-a-* matches fleet-a-01.
            - name: UNREALNET_ZENOH_ROBOTS
              value: fleet-a-*
            - name: UNREALNET_ORT_LIB
              value: /usr/lib/unrealnet/libonnxruntime.so.1.31.1
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          # A client that cannot reach zenohd at start exits; the pod restarts
          # (CrashLoopBackOff) until the router is up.
          # Probes on the health listener (:8081, plain HTTP; see
          # deployment.yaml).
          startupProbe:
            httpGet:
              path: /readyz
              port: health
              scheme: HTTP
            periodSeconds: 2
            failureThreshold: 30
            timeoutSeconds: 2
          readinessProbe:
            httpGet:
              path: /readyz
              port: health
              scheme: HTTP
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: health
              scheme: HTTP
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/unrealnet
              readOnly: true
            - name: tmp
              mountPath: /tmp
            # state.dir: fused-map checkpoints (see deployment.yaml)
            - name: state
              mountPath: /var/lib/unrealnet
            - name: secrets
              mountPath: /run/secrets/unrealnet
              readOnly: true
      volumes:
        - name: secrets
          projected:
            defaultMode: 0440
            sources:
              - secret:
                  name: unrealnet-tokens
                  items:
                    - key: tokens.toml
                      path: tokens.toml
              - secret:
                  name: unrealnet-tls
                  items:
                    - key: tls.crt
                      path: tls.crt
                    - key: tls.key
                      path: tls.key
        - name: config
          projected:
            sources:
              - configMap:
                  name: unrealnet-config
                  items:
                    - key: unrealnet.toml
                      path: unrealnet.toml
              - configMap:
                  name: unrealnet-profiles
                  items:
                    - key: spot.toml
                      path: profiles/spot.toml
                    - key: aliengo.toml
                      path: profiles/aliengo.toml
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
        # state.dir: fused-map checkpoints and the world tiles. A claim of
        # its own (below), so that the maps outlive the pod (a Recreate
        # update, a move to another node), not only a container restart.
        - name: state
          persistentVolumeClaim:
            claimName: unrealnet-fleet-a-state
---
apiVersion: v1
kind: Service
metadata:
  name: unrealnet-fleet-a
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-a
    app.kubernetes.io/part-of: unrealnet
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-a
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
apiVersion: apps/v1
kind: Deployment
metadata:
  name: unrealnet-fleet-b
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-b
    app.kubernetes.io/part-of: unrealnet
spec:
  replicas: 1
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: unrealnet
      app.kubernetes.io/component: fleet
      app.kubernetes.io/instance: fleet-b
  strategy:
    type: Recreate
  template:
    metadata:
      labels:
        app.kubernetes.io/name: unrealnet
        app.kubernetes.io/component: fleet
        app.kubernetes.io/instance: fleet-b
        app.kubernetes.io/part-of: unrealnet
    spec:
      automountServiceAccountToken: false
      enableServiceLinks: false
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: unrealnet
          image: unrealnet:0.1.0
          imagePullPolicy: IfNotPresent
          args: ["serve", "--config", "/etc/unrealnet/unrealnet.toml"]
          ports:
            - name: http
              containerPort: 8080
              protocol: TCP
            - name: grpc
              containerPort: 50051
              protocol: TCP
            # server.health_addr: /healthz, /readyz, /metrics, plain HTTP
            - name: health
              containerPort: 8081
              protocol: TCP
          env:
            # A Zenoh client of the router, serving fleet-b-* only.
            - name: UNREALNET_ZENOH_ENABLED
              value: "true"
            - name: UNREALNET_ZENOH_MODE
              value: client
            - name: UNREALNET_ZENOH_CONNECT
              value: tcp/zenohd:7447
            # Clear the config file's peer listen endpoint.
            - name: UNREALNET_ZENOH_LISTEN
              value: ""
            # no listener: the router is the door (unrealnet.toml's
            # standalone login listener is not used)
            - name: UNREALNET_ZENOH_CONFIG_FILE
              value: ""
            # `*` inside the chunk is sent to Zenoh as `$*` (config.rs,
            # ZenohConfig::robots_key_expr): fleet-a-* matches fleet-a-01.
            - name: UNREALNET_ZENOH_ROBOTS
              value: fleet-b-*
            - name: UNREALNET_ORT_LIB
              value: /usr/lib/unrealnet/libonnxruntime.so.1.31.1
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          # A client that cannot reach zenohd at start exits; the pod restarts
          # (CrashLoopBackOff) until the router is up.
          # Probes on the health listener (:8081, plain HTTP; see
          # deployment.yaml).
          startupProbe:
            httpGet:
              path: /readyz
              port: health
              scheme: HTTP
            periodSeconds: 2
            failureThreshold: 30
            timeoutSeconds: 2
          readinessProbe:
            httpGet:
              path: /readyz
              port: health
              scheme: HTTP
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: health
              scheme: HTTP
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            runAsNonRoot: true
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: config
              mountPath: /etc/unrealnet
              readOnly: true
            - name: tmp
              mountPath: /tmp
            # state.dir: fused-map checkpoints (see deployment.yaml)
            - name: state
              mountPath: /var/lib/unrealnet
            - name: secrets
              mountPath: /run/secrets/unrealnet
              readOnly: true
      volumes:
        - name: secrets
          projected:
            defaultMode: 0440
            sources:
              - secret:
                  name: unrealnet-tokens
                  items:
                    - key: tokens.toml
                      path: tokens.toml
              - secret:
                  name: unrealnet-tls
                  items:
                    - key: tls.crt
                      path: tls.crt
                    - key: tls.key
                      path: tls.key
        - name: config
          projected:
            sources:
              - configMap:
                  name: unrealnet-config
                  items:
                    - key: unrealnet.toml
                      path: unrealnet.toml
              - configMap:
                  name: unrealnet-profiles
                  items:
                    - key: spot.toml
                      path: profiles/spot.toml
                    - key: aliengo.toml
                      path: profiles/aliengo.toml
        - name: tmp
          emptyDir:
            sizeLimit: 64Mi
        # state.dir: fused-map checkpoints and the world tiles. A claim of
        # its own (below), so that the maps outlive the pod (a Recreate
        # update, a move to another node), not only a container restart.
        - name: state
          persistentVolumeClaim:
            claimName: unrealnet-fleet-b-state
---
apiVersion: v1
kind: Service
metadata:
  name: unrealnet-fleet-b
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-b
    app.kubernetes.io/part-of: unrealnet
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-b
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
# Group A's state.dir. ReadWriteOnce is enough: the group is one replica
# and Recreate stops the old pod before the new one mounts it. Size: at
# most limits.max_robots (64) robots, each with fusion.tile_files_per_robot
# (4096) tile files of 81 KiB, the fusion.tiles_in_memory (128) tiles its
# checkpoints write and a 2 MiB checkpoint: 21.1 GiB (`deploy/validate.py`
# checks the request covers it).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: unrealnet-fleet-a-state
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-a
    app.kubernetes.io/part-of: unrealnet
spec:
  accessModes:
    - ReadWriteOnce
  resources:
    requests:
      storage: 24Gi
---
# Group B's state.dir. ReadWriteOnce is enough: the group is one replica
# and Recreate stops the old pod before the new one mounts it. Size: at
# most limits.max_robots (64) robots, each with fusion.tile_files_per_robot
# (4096) tile files of 81 KiB, the fusion.tiles_in_memory (128) tiles its
# checkpoints write and a 2 MiB checkpoint: 21.1 GiB (`deploy/validate.py`
# checks the request covers it).
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: unrealnet-fleet-b-state
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: fleet
    app.kubernetes.io/instance: fleet-b
    app.kubernetes.io/part-of: unrealnet
spec:
  accessModes:
    - ReadWriteOnce
  resources:
    requests:
      storage: 24Gi
