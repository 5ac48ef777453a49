#!/bin/sh
# A cluster's TLS files for mutual TLS: one CA and one P-256 certificate per role, named by
# the role (the certificate's CN is the router's ACL subject).
#
#   configs/cluster/make-certs.sh [--days N] [--san SAN] DIR ROLE...
#   e.g. configs/cluster/make-certs.sh --san IP:10.0.0.1,DNS:router /etc/cpgrl/tls \
#          router learner actor-0 actor-1 actor-2 actor-3 deploy-a1 operator
#
# Writes DIR/ca.pem and DIR/ca.key (made once, reused when present) and DIR/<role>.pem,
# DIR/<role>.key (mode 0600). Every certificate carries SAN (default
# IP:127.0.0.1,DNS:localhost): the router's must name the address clients connect to.
# Roles: router, learner, actor-<id>, deploy-<robot id>, operator (configs/zenoh/
# router-tls-acl.json5). Needs the openssl CLI. Keep ca.key off the cluster's machines.
set -eu
days=365
san="IP:127.0.0.1,DNS:localhost"
while [ $# -gt 0 ]; do
  case "$1" in
    --days) days=$2; shift 2 ;;
    --san) san=$2; shift 2 ;;
    -h|--help) sed -n '2,13p' "$0"; exit 0 ;;
    *) break ;;
  esac
done
if [ $# -lt 2 ]; then
  echo "usage: $0 [--days N] [--san SAN] DIR ROLE..." >&2
  exit 2
fi
dir=$1
shift
command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 1; }
mkdir -p "$dir"
umask 077
if [ ! -f "$dir/ca.pem" ]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$dir/ca.key" -out "$dir/ca.pem" -days "$days" -subj /CN=cpgrl-ca \
    -addext basicConstraints=critical,CA:TRUE -addext keyUsage=critical,keyCertSign,cRLSign \
    2>/dev/null
  chmod 644 "$dir/ca.pem"
fi
ext="$dir/.leaf.ext"
printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=%s\n' "$san" >"$ext"
for role in "$@"; do
  case "$role" in
    */*|*' '*|'') echo "$0: bad role name: '$role'" >&2; exit 2 ;;
  esac
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$dir/$role.key" -out "$dir/$role.csr" -subj "/CN=$role" 2>/dev/null
  openssl x509 -req -in "$dir/$role.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" \
    -CAcreateserial -out "$dir/$role.pem" -days "$days" -extfile "$ext" 2>/dev/null
  rm -f "$dir/$role.csr"
  chmod 644 "$dir/$role.pem"
done
rm -f "$ext"
echo "wrote $dir/ca.pem and $# role certificates: $*"
