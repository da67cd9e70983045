# The stateless API pool: gRPC PredictFeatures / QueryTraversability and
# HTTP /v1/predict on clouds that come with the request. Zenoh is OFF here,
# so these replicas hold no robot state and can be scaled freely (hpa.yaml).
# Per-robot ingestion and fused maps live in the fleet Deployments
# (fleet.yaml), one replica per fleet group; see deploy/README.md.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: unrealnet
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/component: api
    app.kubernetes.io/part-of: unrealnet
spec:
  replicas: 2
  revisionHistoryLimit: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: unrealnet
      app.kubernetes.io/component: api
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxSurge: 1
      maxUnavailable: 0
  template:
    metadata:
      labels:
        app.kubernetes.io/name: unrealnet
        app.kubernetes.io/component: api
        app.kubernetes.io/part-of: unrealnet
    spec:
      automountServiceAccountToken: false
      enableServiceLinks: false
      # `serve` drains on SIGINT: the image sets STOPSIGNAL SIGINT (container
      # runtimes use the image's stop signal).
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      topologySpreadConstraints:
        - maxSkew: 1
          topologyKey: kubernetes.io/hostname
          whenUnsatisfiable: ScheduleAnyway
          labelSelector:
            matchLabels:
              app.kubernetes.io/name: unrealnet
              app.kubernetes.io/component: api
      containers:
        - name: unrealnet
          # Built with `docker build -f deploy/Dockerfile -t unrealnet:0.1.0 .`
          # and pushed to your registry; kustomization.yaml sets the name.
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
            - name: UNREALNET_ZENOH_ENABLED
              value: "false"
            - name: UNREALNET_ORT_LIB
              value: /usr/lib/unrealnet/libonnxruntime.so.1.31.1
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
          # The model loads before the sockets bind, so /readyz answering
          # means the model is loaded. The probes use the health listener
          # (server.health_addr, :8081, plain HTTP, no token, its own
          # connection limits): a neighbour holding the API's per-IP slots
          # (the kubelet shares the node's address) cannot fail them.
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
            # state.dir: fused-map checkpoints
            - name: state
              mountPath: /var/lib/unrealnet
            # tokens.toml, tls.crt, tls.key (auth.tokens_file, tls.*_file)
            - name: secrets
              mountPath: /run/secrets/unrealnet
              readOnly: true
      volumes:
        # The tokens (hashes only) and the server certificate: Secrets, not
        # ConfigMaps (secret.example.yaml; deploy/README.md, "Secrets").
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
        # Fused-map checkpoints (state.dir): an emptyDir survives container
        # restarts (crash, OOM kill) but not the pod's deletion or
        # rescheduling. For maps that outlive the pod, replace it with a
        # PersistentVolumeClaim (ReadWriteOnce, ~2 MiB per robot at the
        # default grid) and keep replicas: 1, or one claim per replica. The
        # pod's fsGroup (10001) makes it writable.
        - name: state
          emptyDir:
            sizeLimit: 256Mi
