#!/usr/bin/env bash
# Development secrets for deploy/docker-compose.yml (mounted read-only at
# /run/secrets/unrealnet): a token per role and a self-signed certificate for
# localhost. NOT for production: use your CA (or cert-manager) and
# `unrealnet token new` (deploy/README.md, "Secrets").
#
#   bash deploy/secrets/make-dev-secrets.sh [ROBOT_GLOB]    # default: *
#
# Writes, next to this script (git ignores them):
#   tokens.toml          [[tokens]] entries: SHA-256 hashes only
#   tokens.txt           the tokens themselves (role: token), mode 0600:
#                        hand them out, then delete the file
#   tls.crt, tls.key     self-signed, CN/SAN localhost and 127.0.0.1
#   zenoh-credentials.txt  `dev-robot:<password>`, the login the standalone
#                        container's Zenoh listener asks for (its user is
#                        the robot token's entry name: the service holds a
#                        Zenoh login to that entry's robots)
#                        (deploy/zenoh/listener-login.json5), mode 0640
# Needs openssl and sha256sum. Refuses to overwrite existing files.
set -euo pipefail
cd "$(dirname "$0")"
robots="${1:-*}"
for f in tokens.toml tokens.txt tls.crt tls.key zenoh-credentials.txt; do
  if [[ -e "$f" ]]; then echo "$f exists: remove it first" >&2; exit 1; fi
done
umask 077
: > tokens.txt
for role in robot planner admin; do
  token="unrealnet_$(openssl rand -hex 32)"
  hash="$(printf '%s' "$token" | sha256sum | cut -d' ' -f1)"
  printf '%s: %s\n' "$role" "$token" >> tokens.txt
  {
    printf '[[tokens]]\nname = "dev-%s"\nsha256 = "%s"\nrole = "%s"\n' "$role" "$hash" "$role"
    if [[ "$role" == robot ]]; then printf 'robots = ["%s"]\n' "$robots"; fi
    printf '\n'
  } >> tokens.toml
done
openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
  -days 30 -subj "/CN=localhost" \
  -addext "subjectAltName=DNS:localhost,IP:127.0.0.1" \
  -keyout tls.key -out tls.crt 2>/dev/null
printf 'dev-robot:%s\n' "$(openssl rand -hex 24)" > zenoh-credentials.txt
# The container runs as uid 10001: let it read the bind-mounted files.
chmod 0644 tokens.toml tls.crt
chmod 0640 tls.key zenoh-credentials.txt
echo "wrote $(pwd)/{tokens.toml,tokens.txt,tls.crt,tls.key,zenoh-credentials.txt}; the tokens are in tokens.txt" >&2
echo "tls.key is mode 0640: give it to uid/gid 10001 (sudo chown 10001:10001 tls.key) or the container cannot read it" >&2
