#!/usr/bin/env bash
# Makes the keys of a secured run (docs/security.md) with openssl: a certificate
# authority, the router's certificate for ROUTER_HOST, and one client certificate
# per role (common name = role: plant, agent1, agent2, supervisor).
#
#   scripts/make-certs.sh ROUTER_HOST [OUT_DIR]    (OUT_DIR default launch/secure/certs)
#
# ROUTER_HOST is the name or IP address the clients connect to (tls/ROUTER_HOST:7447).
# Copy ca.pem and ROLE.pem + ROLE-key.pem to the host of each role; router.pem,
# router-key.pem stay on the router's host; ca-key.pem stays with whoever signs.
# Nothing here is committed (.gitignore).
set -euo pipefail
host="${1:?usage: scripts/make-certs.sh ROUTER_HOST [OUT_DIR]}"
out="${2:-launch/secure/certs}"
days=365
mkdir -p "$out"
umask 077

if [ -e "$out/ca.pem" ]; then
  echo "$out/ca.pem exists: reusing that CA (delete $out to start over)"
else
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days "$days" \
    -subj "/CN=hmc CA" -keyout "$out/ca-key.pem" -out "$out/ca.pem" 2>/dev/null
fi

# issue NAME SUBJECT_ALT_NAME
issue() {
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/CN=$1" \
    -keyout "$out/$1-key.pem" -out "$out/$1.csr" 2>/dev/null
  openssl x509 -req -in "$out/$1.csr" -CA "$out/ca.pem" -CAkey "$out/ca-key.pem" \
    -CAcreateserial -days "$days" -out "$out/$1.pem" \
    -extfile <(printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\n' "$2") 2>/dev/null
  rm "$out/$1.csr"
}

case "$host" in
  *[!0-9.]*) router_san="DNS:$host" ;;
  *) router_san="IP:$host" ;;
esac
issue router "$router_san"
for role in plant agent1 agent2 supervisor; do
  issue "$role" "DNS:$role"
done
chmod 644 "$out"/*.pem
chmod 600 "$out"/*-key.pem
echo "keys of a secured run in $out (router: $router_san)"
