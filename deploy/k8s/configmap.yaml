# The service config and the robot profiles, mounted together at
# /etc/unrealnet (a projected volume, see deployment.yaml and fleet.yaml).
#
# unrealnet.toml is a copy of deploy/unrealnet.toml and the profiles are
# verbatim copies of crates/unrealnet-core/profiles/spot.toml and crates/unrealnet-core/profiles/aliengo.toml;
# `python deploy/validate.py` fails when they drift apart.
# Per-Deployment differences (Zenoh on/off, client mode, the robots a
# replica serves) are environment overrides in the Deployments, not here.
# After editing: `kubectl -n unrealnet rollout restart deployment` (the
# service reads its config once, at start).
apiVersion: v1
kind: ConfigMap
metadata:
  name: unrealnet-config
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/part-of: unrealnet
data:
  unrealnet.toml: |
    # unrealnet service configuration: container / cluster profile.
    #
    # This is the file the image ships at /etc/unrealnet/unrealnet.toml and runs
    # by default (`unrealnet serve --config /etc/unrealnet/unrealnet.toml`).
    # The schema is `crates/unrealnet-service/src/config.rs`: every section and every field is optional
    # (a missing one takes the default shown here), and an unknown key is an
    # error, so a typo fails at start-up instead of being ignored.
    #
    # Precedence, lowest to highest: defaults < this file < environment < flags.
    #   Environment: UNREALNET_HTTP_ADDR, UNREALNET_GRPC_ADDR, UNREALNET_MODEL,
    #     UNREALNET_ZENOH_ENABLED (true|false), UNREALNET_ZENOH_MODE,
    #     UNREALNET_ZENOH_LISTEN, UNREALNET_ZENOH_CONNECT (comma-separated
    #     endpoints; an empty value clears the list), UNREALNET_ZENOH_ROBOTS,
    #     UNREALNET_STATE_DIR (empty: checkpoints off).
    #   Secrets (deploy/README.md, "Secrets"): UNREALNET_AUTH_ENABLED,
    #     UNREALNET_AUTH_TOKENS_FILE, UNREALNET_TLS_ENABLED,
    #     UNREALNET_TLS_CERT_FILE, UNREALNET_TLS_KEY_FILE,
    #     UNREALNET_TLS_CLIENT_CA_FILE (an empty path: none).
    #   Flags of `unrealnet serve`: --http-addr, --grpc-addr, --model,
    #     --zenoh-listen, --zenoh-connect (repeatable), --no-zenoh.
    # Not configured here: UNREALNET_ORT_LIB (path of libonnxruntime.so.1.31.1;
    # the image sets it to /usr/lib/unrealnet/libonnxruntime.so.1.31.1).

    [server]
    # HTTP/JSON API, web view, /healthz, /readyz and /metrics.
    # 0.0.0.0 so the port is reachable from outside the container.
    # Default: "127.0.0.1:8080".
    http_addr = "0.0.0.0:8080"
    # gRPC API (unrealnet.v1.Unrealnet), grpc.health.v1 and server reflection.
    # Default: "127.0.0.1:50051".
    grpc_addr = "0.0.0.0:50051"
    # A listener of its own for /healthz, /readyz and /metrics (plain HTTP, no
    # token, no TLS; for probes and scrapers on an internal network, firewalled
    # apart from the API), with its own connection limits: a neighbour holding
    # the API's per-IP slots cannot take the probes down. The API's listener
    # keeps answering them too. e.g. "0.0.0.0:8081"; "": none. Default: "".
    # Here the probes (deploy/k8s, the image's HEALTHCHECK) and Prometheus use it.
    health_addr = "0.0.0.0:8081"
    # Largest accepted request (gRPC message or HTTP body), bytes; at least 1024.
    # 64 MiB fits a ~130k-point cloud with extra fields. Default: 67108864.
    max_message_bytes = 67108864
    # Open connections per front-end (gRPC and HTTP each); one past it is closed
    # at once and counted (unrealnet_connections_refused_total). Default: 1024.
    max_connections = 1024
    # Open connections per front-end from one peer IP address. Default: 256.
    max_connections_per_ip = 256
    # Seconds a client has to send a request's headers (HTTP/1) or its first
    # bytes before the connection is closed. Default: 10.0.
    header_timeout_s = 10.0
    # Seconds a connection may stay without a byte either way before it is
    # closed; must exceed keepalive_s. Default: 120.0.
    idle_timeout_s = 120.0
    # Seconds between HTTP/2 keep-alive pings; a peer that does not answer one
    # within the same time is dropped. Default: 20.0.
    keepalive_s = 20.0
    # Longest a request may run, s; a caller's shorter deadline (grpc-timeout,
    # HTTP x-request-timeout-ms) wins; past it: DEADLINE_EXCEEDED / 504.
    # Default: 30.0.
    request_timeout_s = 30.0
    # Concurrent HTTP/2 streams (gRPC calls) per connection. Default: 64.
    max_streams_per_connection = 64
    # Open cost-map subscriptions (gRPC streams) in all. Default: 256.
    max_subscriptions = 256
    # Request body bytes in flight, all gRPC calls and HTTP requests together,
    # at least max_message_bytes: a request whose bytes would pass it is
    # refused as they arrive (gRPC RESOURCE_EXHAUSTED, HTTP 400 naming it), so
    # concurrent large requests cannot sum in memory. Default: 268435456 (256 MiB).
    max_request_bytes_in_flight = 268435456
    # Seconds SIGTERM waits for in-flight requests before exiting anyway
    # (streams end with a final status at once). Default: 5.0.
    shutdown_grace_s = 5.0

    [model]
    # The ONNX model. An absolute path is used as is; a relative one is looked up
    # from the working directory, beside the executable, in the source tree and
    # under /usr/share/unrealnet/. Default: "models/unrealnet-v1.onnx".
    path = "/usr/share/unrealnet/models/unrealnet-v1.onnx"
    # Threads per inference (ONNX Runtime intra-op); at least 1. Default: 2.
    # ONNX Runtime sessions running scans side by side, 1 to 16. Default: 1.
    # A fleet server: one session per core of one thread each (the k8s
    # manifests give 2 cores) fuses more scans per second than one session of
    # two threads (docs/benchmarks.md, "Fleet load"); one robot alone gets its
    # map sooner from sessions = 1, intra_threads = 2.
    intra_threads = 1
    sessions = 2
    # Idle ONNX Runtime threads spin between runs (a busy core). Default: false.
    spinning = false
    # Pin the model file's SHA-256 (64 hex digits; `sha256sum` of the file, also
    # in GetModelInfo): any other content is refused before it is parsed.
    # Default: not pinned.
    # sha256 = "<64 hex digits>"
    # Apply the model's trav_calibration: p with its feature dependence (2.4.1:
    # comonotone, the minimum of the features' CDFs) through its monotone map
    # (2.4.1: only ever lowers p). With it every test set, the real room
    # included, meets the risk targets (docs/results.md, "Risk"); false: the
    # paper's product, unmapped. Default: true.
    trav_calibration = true

    [limits]
    # Largest accepted cloud, points; at least 1. Default: 1048576.
    max_points = 1048576
    # Most robots tracked (fused maps kept) at once; at least 1. Default: 64.
    max_robots = 64
    # A robot that sent no scan or pose for this long (s) gives its slot (map,
    # worker, metric series) to a new robot when max_robots are tracked; > 0.
    # Default: 600.
    robot_idle_expiry_s = 600.0
    # The same for a robot none of whose scans was ever fused (only refusals,
    # e.g. a flood of junk ids); the shorter of the two applies. Default: 30.
    unfused_robot_expiry_s = 30.0
    # Scans per second accepted from one robot (bursts of as many); more are
    # refused with RESOURCE_EXHAUSTED and counted
    # (unrealnet_scans_rate_limited_total). Default: 50.0.
    max_scans_per_s = 50.0
    # A gap in a robot's numbering (sequence numbers, or whole periods between
    # ROS 2 stamps) of more than this many scans is the sender restarting its
    # numbering (or a forged number): counted in
    # unrealnet_sequence_restarts_total, never as scans lost in transport;
    # 1..=1000000. Default: 1000.
    max_sequence_gap = 1000
    # Most robots tracked at once that one sender brought: a token's entry (auth
    # on), a peer address (auth off), or all anonymous Zenoh peers together; a
    # new id past it is refused (RESOURCE_EXHAUSTED naming this key), so one
    # caller cannot take every max_robots slot. Authenticated Zenoh peers are
    # held to their tokens-file robots by access control instead. At least 1.
    # Default: 32.
    max_robots_per_source = 32
    # Path queries (CheckPath, POST /v1/robots/{robot}/path, unrealnet/query/path):
    # most poses (1..=1000000; Default: 10000), most footprint cells summed over
    # the poses (an upper bound from the footprint's extent, checked before any
    # work; Default: 4000000) and most cells an answer lists as the reason a path
    # is unsafe (Default: 1000).
    max_path_poses = 10000
    max_path_cells = 4000000
    max_path_unsafe_cells = 1000
    # Region queries (GetRegion, GET /v1/robots/{robot}/region, cost maps and
    # path queries of a region): most cells of an answer (Default: 1000000) and
    # most world cells of the fused map's size looked at (the answer's cells
    # times its coarsening squared; Default: 4000000).
    max_region_cells = 1000000
    max_region_world_cells = 4000000
    # Most cells (cells_per_side squared) of a map sent inline with a
    # traversability query, checked before anything is allocated (500 x 500);
    # at least 1. Default: 250000.
    max_inline_map_cells = 250000
    # Largest inscribed (inflation) radius of a Nav2 / occupancy cost-map query,
    # in cells of the queried map (2 m at 0.05 m); at least 1. Default: 40.
    max_inscribed_radius_cells = 40
    # World box, m: a pose (map_from_sensor) with |x| or |y| over world_box_m, or
    # |z| over world_box_z_m, is refused; both positive. Defaults: 100000.0
    # (+-100 km) and 10000.0 (+-10 km).
    world_box_m = 100000.0
    world_box_z_m = 10000.0

    [fusion]
    # Per-robot fused maps: world-aligned, robot-centred, scrolling.
    # Cell edge, m; the model is trained at 0.05 m. Default: 0.05.
    cell_size_m = 0.05
    # Cells per side, 1..=8192 (200 x 0.05 m = 10 m). Default: 200.
    cells_per_side = 200
    # A cloud without its own pose takes the robot's pose message nearest in time
    # if it is within this many ms; otherwise the cloud is refused; >= 0.
    # Default: 200.0.
    max_pose_age_ms = 200.0
    # Assumed correlation of successive predictions' errors, in [0, 1]: a fused
    # cell's variance never goes below this times the latest prediction's (the
    # same network misreads a place the same way scan after scan); 0 is the
    # paper's plain filter. Default: 0.5.
    error_correlation = 0.5
    # The change-aware filter (docs/service.md, "The fused map: change, evidence
    # and unknown cells"); every key optional, the defaults shown.
    # process_noise: per feature, how fast a cell's variance grows while it is
    # not updated, unit^2 per second, each in [0, 1000]; a table by feature name,
    # features left out keep their defaults. Defaults: terrain, elevation, step
    # 0.0025 m^2/s (a height unseen for 1 s gains a stddev of 5 cm, for 10 s
    # 16 cm); local_slope, slope 0.0025 rad^2/s; local_rough, rough 0.0004 m^2/s.
    process_noise = { terrain = 0.0025, elevation = 0.0025, step = 0.0025, local_slope = 0.0025, local_rough = 0.0004, slope = 0.0025, rough = 0.0004 }
    # innovation_gate: a measured value further than this many stddevs of the
    # map's estimate from it re-initialises the cell (an obstacle put on floor
    # mapped free); > 0, inf turns re-initialisation off. Default: 3.0.
    innovation_gate = 3.0
    # observed_hold_s: how long a cell measured with points ignores the
    # network's inferred values, s, in [0, 86400]. Default: 0.15.
    observed_hold_s = 0.15
    # clearing: visibility clearing, rays passing below a mapped elevation clear
    # it (an obstacle taken away). Default: true.
    clearing = true
    # clearing_margin_m, clearing_sigmas: a ray clears a cell only when it passes
    # below the fused elevation by more than this many metres and this many of
    # its stddevs, each in [0, 100]. Defaults: 0.1, 2.0.
    clearing_margin_m = 0.1
    clearing_sigmas = 2.0
    # World tiles each robot keeps in memory (32 x 32 cells, about 81 KiB each):
    # what scrolled out of the window, for when the robot returns and for region
    # queries. Past it the least recently used go to state.dir/tiles/<robot>/,
    # or are dropped and counted (unrealnet_tiles_dropped_total) without a
    # state.dir. At least the 64 one window overlaps, at most 65536.
    # Default: 128 (10 MiB a robot).
    tiles_in_memory = 128
    # World tiles all robots together hold in memory: each robot's share is
    # min(tiles_in_memory, this / robots tracked), and a scan that takes the
    # total past it makes the robots above their share spill down to it
    # (unrealnet_tiles_in_memory shows the total). At least 64 times
    # limits.max_robots, at most 4194304. Default: 4096 (324 MiB).
    tiles_in_memory_total = 4096
    # Tile files each robot keeps in state.dir/tiles/<robot>/ (81 KiB each).
    # Past it the file of the tile farthest from the robot is removed, counted
    # (unrealnet_tiles_forgotten_total) and logged: that area is forgotten.
    # Checkpoints also write the tiles a robot holds (tiles_in_memory), so the
    # state volume holds at most limits.max_robots x (this + tiles_in_memory)
    # tile files: size it for that. 1 to 1048576. Default: 4096 (324 MiB a robot,
    # about a 1 km walk).
    tile_files_per_robot = 4096
    # The filter without change-awareness: process_noise 0 for every feature,
    # innovation_gate = inf, observed_hold_s = 0.0, clearing = false.

    [state]
    # Fused maps that survive restarts: each robot's map is checkpointed to
    # <dir>/<robot-id>.unrealnet-map (atomically, SHA-256-checksummed) every
    # checkpoint_interval_s when it changed, and at shutdown, and reloaded at
    # start (a corrupt or foreign file is logged, counted in
    # unrealnet_checkpoints_skipped_total and skipped). A volume: compose's
    # `unrealnet-state`, the Kubernetes Deployment's `state`. Leave dir out to
    # turn checkpoints off (the CLI's default); UNREALNET_STATE_DIR overrides it
    # (empty: off). Default: not set.
    dir = "/var/lib/unrealnet"
    # Seconds between checkpoints, 1 to 86400. Default: 30.0.
    checkpoint_interval_s = 30.0

    [zenoh]
    # Open a Zenoh session at all (false: gRPC/HTTP only). Default: true.
    enabled = true
    # "peer" or "client". Standalone container: a peer that robots connect to on
    # 7447. Behind a zenohd router (docker-compose, Kubernetes) the deployment
    # overrides this with UNREALNET_ZENOH_MODE=client and
    # UNREALNET_ZENOH_CONNECT=tcp/<router>:7447. Default: "peer".
    mode = "peer"
    # Endpoints to listen on (peer mode), e.g. "tcp/0.0.0.0:7447",
    # "tcp/[::]:7447". Default: [] (listen on nothing).
    listen = ["tcp/0.0.0.0:7447"]
    # Endpoints to connect to, e.g. a router "tcp/zenohd:7447"; client mode
    # needs at least one. Default: [].
    connect = []
    # Multicast scouting (discovery on the LAN). Off: explicit endpoints only,
    # which is what works across container networks. Default: false.
    multicast_scouting = false
    # Zenoh's own security (user/password login, TLS, access control): a Zenoh
    # json5 config used as the session's base; mode, listen, connect and
    # multicast_scouting here always win. With the access-control router
    # deploy/zenoh/router-acl.json5, replicas load deploy/zenoh/service-client.json5
    # (deploy/README.md, "Zenoh security"). The standalone container's listener
    # asks every peer for a login: deploy/zenoh/listener-login.json5, copied
    # into the image here, reads the dictionary from the mounted secret
    # /run/secrets/unrealnet/zenoh-credentials.txt. Behind a router (compose,
    # Kubernetes: client mode, no listener) the deployments set
    # UNREALNET_ZENOH_CONFIG_FILE="" (none), or service-client.json5 for the
    # access-control router. Default: none.
    config_file = "/etc/unrealnet/zenoh-listener.json5"
    # With [auth] on, serve a listener that does not ask its peers to
    # authenticate (no transport.auth.usrpwd.dictionary_file, no mutual TLS on
    # every tls/ endpoint in config_file): anyone who reaches the port could
    # publish for any robot. Refused at start unless true (then a warning at
    # every start). Default: false.
    allow_anonymous = false
    # First key segment of the service's keys:
    #   {key_prefix}/robots/{robot}/cloud    robot -> service (RobotCloud protobuf)
    #   {key_prefix}/robots/{robot}/pose     robot -> service (RobotPose)
    #   {key_prefix}/robots/{robot}/costmap  service -> all (TraversabilityResponse)
    #   {key_prefix}/query/costmap           queryable (TraversabilityRequest)
    # One key segment without wildcards. Default: "unrealnet".
    key_prefix = "unrealnet"
    # The robots this replica serves: one key-expression segment matched against
    # {robot}, e.g. "*" (all), "fleet-a-*". Replicas split a fleet by disjoint
    # expressions (Kubernetes: UNREALNET_ZENOH_ROBOTS per fleet Deployment).
    # Default: "*".
    robots = "*"
    # Also ingest ROS 2 sensor_msgs/PointCloud2 and nav_msgs/Odometry (CDR) from
    # rmw_zenoh and zenoh-bridge-ros2dds keys, as well as
    # geometry_msgs/PoseStamped, geometry_msgs/PoseWithCovarianceStamped and
    # tf2_msgs/TFMessage (a pose covariance makes the fused heights less
    # certain); the robot id is the topic's namespace. Default: true.
    ros = true
    # Robot id for ROS topics without a namespace (e.g. a bare /points):
    # 1-64 characters of A-Z a-z 0-9 _ -. Default: "robot".
    ros_default_robot = "robot"
    # Robot profile of the cost maps published on {key_prefix}/robots/{robot}/costmap
    # after each update: a preset, "spot" or "aliengo". Default: "spot".
    publish_profile = "spot"
    # Risk tolerance of the published cost maps (probabilistic method): the
    # largest accepted probability that a cell is untraversable, in (0, 1].
    # Default: 0.1.
    publish_risk_tolerance = 0.1

    [auth]
    # Bearer tokens with roles on gRPC (`authorization: Bearer <token>`
    # metadata) and HTTP (`Authorization: Bearer <token>`, or `?access_token=`
    # for the web view's browser). Roles: robot (ingest for / read the robots its
    # `robots` globs match), planner (queries and reads, no ingestion), admin.
    # /healthz, /readyz, /metrics, the web view page and grpc.health.v1 stay
    # open. Off by default (the default addresses are loopback); on here, where
    # every port is 0.0.0.0. Default: false.
    enabled = true
    # The tokens file: [[tokens]] entries of name, sha256 (hex SHA-256 of the
    # token; the token itself is stored nowhere), role and robots; made with
    # `unrealnet token new --name N --role robot --robots 'fleet-a-*'`. A mounted
    # secret: Kubernetes Secret unrealnet-tokens (k8s/secret.example.yaml),
    # compose deploy/secrets/tokens.toml. Read once at start. Default: "" (none).
    tokens_file = "/run/secrets/unrealnet/tokens.toml"

    [tls]
    # TLS on both gRPC and HTTP (rustls; ALPN h2 and http/1.1): plaintext
    # connections are refused. Default: false.
    enabled = true
    # The server's certificate chain and private key, PEM. Mounted secrets:
    # Kubernetes Secret unrealnet-tls (`kubectl create secret tls`, or
    # cert-manager), compose deploy/secrets/tls.crt and tls.key. The certificate
    # must name the address clients dial (the Service's DNS name, or the host).
    # Default: "" (none).
    cert_file = "/run/secrets/unrealnet/tls.crt"
    key_file = "/run/secrets/unrealnet/tls.key"
    # CA certificates (PEM) that client certificates must chain to: set it for
    # mutual TLS (every client, probes included, then needs a certificate).
    # Default: "" (no client certificates asked for).
    client_ca_file = ""

    [ros2]
    # Every robot's fused map as ROS 2 topics over Zenoh, in the robot's
    # namespace: nav_msgs/msg/OccupancyGrid on /{robot}/{occupancy_topic} and
    # grid_map_msgs/msg/GridMap on /{robot}/{grid_map_topic} (docs/ros2.md).
    # Needs zenoh.enabled. Default: true.
    publish = true
    # ROS 2 domain id of the rmw_zenoh keys and liveliness tokens, 0..=232.
    # Default: 0.
    domain_id = 0
    # rmw_zenoh publications (ROS 2 Jazzy or newer with rmw_zenoh_cpp): typed
    # keys {domain}/{robot}/{topic}/{dds type}/{RIHS01 hash}, rmw_zenoh's
    # attachment on each sample, and liveliness tokens. Default: true.
    rmw_zenoh = true
    # Also the bare keys {bridge_prefix/}{robot}/{topic} that
    # zenoh-bridge-ros2dds maps to DDS topics. Default: true.
    bridge = true
    # Key segments before the bare keys, e.g. "fleet" when the bridge runs with
    # a namespace/prefix; "" for none. Default: "".
    bridge_prefix = ""
    # The ROS node name in the liveliness tokens (A-Z a-z 0-9 _).
    # Default: "unrealnet".
    node_name = "unrealnet"
    # Topic names under the robot's namespace (segments of A-Z a-z 0-9 _ joined
    # by /). Defaults: "traversability/occupancy", "traversability/grid_map".
    occupancy_topic = "traversability/occupancy"
    grid_map_topic = "traversability/grid_map"
    # header.frame_id of both messages: the frame the robots' odometry is in
    # (the fused map is world-aligned in it). Default: "map".
    frame_id = "map"
    # Robot profile (a preset, "spot" or "aliengo") and risk tolerance in
    # (0, 1] of the OccupancyGrid values and of the GridMap's traversability
    # layer. Planners needing another profile or risk query gRPC/HTTP/Zenoh.
    # Defaults: "spot", 0.1.
    profile = "spot"
    risk_tolerance = 0.1
    # unknown: what cells without points within unknown_horizon_s are in both
    # messages: "unknown" (OccupancyGrid -1, traversability NaN), "lethal" (100,
    # 0), "inferred" (costed from the network's inferred values) or "free" (0,
    # 1). Default: "unknown", so a guess never reaches a planner as free.
    unknown = "unknown"
    # unknown_horizon_s: how long a cell stays measured after its latest scan
    # with points, s on the robot's clock, in (0, 3600]. Default: 10.0.
    unknown_horizon_s = 10.0
    # Most publications per robot per second, in (0, 100]; updates in between
    # fold into the next publication (the latest map). Default: 2.0.
    max_rate_hz = 2.0
    # rmw_zenoh durability: true = TRANSIENT_LOCAL, keep last 1 (as ROS map
    # topics are; a subscriber that joins later, e.g. Nav2's StaticLayer, gets
    # the latest map at once from the publisher's cache), false = volatile.
    # Default: true.
    transient_local = true

    [robot_defaults]
    # Every robot's setup unless its own [robots.NAME] section says otherwise
    # (field by field). A ROS cloud's pose is the robot's odometry (of its base)
    # interpolated at the cloud's stamp, times the sensor's mount
    # base_from_sensor. The mount of a cloud in frame F (PointCloud2.header.frame_id)
    # is, in order: identity when F is the base frame; the chain base .. F on the
    # robot's /tf_static and /tf; base_from_sensor below when sensor_frame is F
    # or unset; identity when no base frame is known at all; otherwise the cloud
    # is refused naming both frames.
    # base_frame: the robot's base frame when it sends no odometry (the
    # odometry's child_frame_id wins). Default: not set.
    # base_frame = "base_link"
    # base_from_sensor: the sensor's pose on the base, metres and degrees (roll,
    # pitch, yaw about x, y, z; a positive pitch tilts the sensor down), or
    # rotation_xyzw = [x, y, z, w]. Default: not set.
    # base_from_sensor = { translation_m = [0.3, 0.0, 0.2], rotation_rpy_deg = [0.0, 10.0, 0.0] }
    # sensor_frame: the frame that mount is for (not set: any frame without a
    # transform on /tf_static). Default: not set.
    # sensor_frame = "lidar"
    # self_filter: up to 16 boxes in the base frame (x forward, y left, z up, m;
    # corners within +-100 m, min_m below max_m on every axis) whose points are
    # dropped before the model and the ray casting: the robot's own body and
    # legs. ROS 2 clouds reach the base frame through the mount resolved above;
    # unrealnet protobuf clouds through base_from_sensor, or identity when it is
    # not set (the boxes are then in the sensor frame). Dropped points:
    # unrealnet_self_filtered_points_total. A robot's own list replaces this one
    # whole (self_filter = [] turns it off for that robot). Default: not set.
    # A Spot-sized body and legs around base_link:
    # self_filter = [ { min_m = [-0.5, -0.3, -0.7], max_m = [0.5, 0.3, 0.2] } ]

    # [robots.spot-01]
    # A robot's own setup, same fields as [robot_defaults]; NAME is the robot id
    # (the ROS namespace). At most 4096 sections.
    # base_from_sensor = { translation_m = [0.3, 0.0, 0.2], rotation_rpy_deg = [0.0, 10.0, 0.0] }
    # sensor_frame = "os_sensor"

---
# The preset robot profiles. The service's presets (`spot`, `aliengo`) are
# compiled into the binary from these same files; this ConfigMap makes them
# readable in the pod (/etc/unrealnet/profiles/*.toml), e.g. for
# `kubectl exec ... -- unrealnet traversability --robot /etc/unrealnet/profiles/spot.toml ...`
# and as the reference for clients that send custom critical values.
# Editing it does NOT change the service's presets.
apiVersion: v1
kind: ConfigMap
metadata:
  name: unrealnet-profiles
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/part-of: unrealnet
data:
  spot.toml: |
    # Boston Dynamics Spot.
    # step 0.30 m and slope 30 deg (0.52 rad) are the manufacturer's published
    # limits (Spot specifications: "max step height 30 cm", "slopes +-30 deg").
    # The rest are argued, not measured: a foot (~5 cm pad) copes with a foothold
    # tilted 40 deg (0.70 rad) and 4 cm of unevenness under it; body-scale
    # unevenness of 8 cm is about a third of its ~0.5 m leg clearance.
    name = "spot"
    inscribed_radius_m = 0.25   # half of Spot's 0.5 m body width
    footprint_m = [1.1, 0.5]    # body length x width (Spot specifications: 1100 x 500 mm)

    [critical]
    step = 0.30          # m
    local_slope = 0.70   # rad
    local_rough = 0.04   # m
    slope = 0.52         # rad
    rough = 0.08         # m

  aliengo.toml: |
    # Unitree AlienGo (standing height ~0.4 m, two 0.25 m leg links).
    # Argued values, not a published spec: about half Spot's step (0.15 m),
    # slopes of 25 deg (0.44 rad) for the body and 35 deg (0.61 rad) under a
    # foot, and proportionally less unevenness for its smaller (~2 cm) feet.
    name = "aliengo"
    inscribed_radius_m = 0.15   # half of its ~0.3 m body width
    footprint_m = [0.65, 0.31]  # body length x width (Unitree: 650 x 310 mm)

    [critical]
    step = 0.15          # m
    local_slope = 0.61   # rad
    local_rough = 0.025  # m
    slope = 0.44         # rad
    rough = 0.05         # m
