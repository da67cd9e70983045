# The service's tokens: a Secret mounted at /run/secrets/unrealnet
# (deployment.yaml, fleet.yaml; auth.tokens_file in deploy/unrealnet.toml).
#
# EXAMPLE VALUES: the all-zero hashes below belong to no token, so as
# applied nobody can call the API (every request is 401) until you replace
# them. Make each token and its entry with
#
#   unrealnet token new --name fleet-a --role robot --robots 'fleet-a-*'
#   unrealnet token new --name planner --role planner
#
# (the first line printed is the token: hand it to the client, it is stored
# nowhere; the [[tokens]] entry holds only its SHA-256), then create the
# Secret from the file instead of applying this one:
#
#   kubectl -n unrealnet create secret generic unrealnet-tokens \
#     --from-file=tokens.toml=./tokens.toml --dry-run=client -o yaml | kubectl apply -f -
#   kubectl -n unrealnet rollout restart deployment   # read once, at start
#
# The server certificate is the Secret unrealnet-tls (type kubernetes.io/tls,
# keys tls.crt and tls.key), not in this repository:
#
#   kubectl -n unrealnet create secret tls unrealnet-tls --cert=tls.crt --key=tls.key
#
# or a cert-manager Certificate with secretName: unrealnet-tls, for the names
# clients dial (unrealnet.unrealnet.svc, unrealnet-fleet-a.unrealnet.svc, ...).
apiVersion: v1
kind: Secret
metadata:
  name: unrealnet-tokens
  namespace: unrealnet
  labels:
    app.kubernetes.io/name: unrealnet
    app.kubernetes.io/part-of: unrealnet
type: Opaque
stringData:
  tokens.toml: |
    # name: shown in logs and refusals; sha256: hex SHA-256 of the token;
    # role: robot | planner | admin; robots: ids or globs (robot role only).
    [[tokens]]
    name = "fleet-a"
    sha256 = "0000000000000000000000000000000000000000000000000000000000000000"
    role = "robot"
    robots = ["fleet-a-*"]

    [[tokens]]
    name = "planner"
    sha256 = "0000000000000000000000000000000000000000000000000000000000000001"
    role = "planner"

    [[tokens]]
    name = "admin"
    sha256 = "0000000000000000000000000000000000000000000000000000000000000002"
    role = "admin"
