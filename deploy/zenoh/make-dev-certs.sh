#!/usr/bin/env bash
# Development TLS material for router-tls.json5 / node-tls.json5: a throw-away CA, a router
# certificate for NAME (a host name, or an IP address), and one client certificate for mTLS.
# For a real deployment use your organisation's CA; these keys are unencrypted.
#
#   deploy/zenoh/make-dev-certs.sh DIR [NAME]      # NAME default: router
set -euo pipefail
[[ $# -ge 1 ]] || { echo "usage: $0 DIR [ROUTER_NAME]" >&2; exit 2; }
dir=$1
name=${2:-router}
command -v openssl >/dev/null || { echo "make-dev-certs: error: openssl not found" >&2; exit 2; }
mkdir -p "$dir"
cd "$dir"
# The name clients dial must be in the router certificate's subjectAltName.
if [[ "$name" =~ ^[0-9.]+$ || "$name" == *:* ]]; then san="IP:$name"; else san="DNS:$name"; fi

openssl req -x509 -newkey rsa:2048 -nodes -days 365 -subj "/CN=bftslam dev CA" \
    -keyout ca-key.pem -out ca.pem 2>/dev/null
issue() {  # issue NAME SUBJECT_ALT_NAME: NAME-key.pem and NAME.pem signed by the CA
    openssl req -newkey rsa:2048 -nodes -subj "/CN=$1" -keyout "$1-key.pem" -out "$1.csr" 2>/dev/null
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -days 365 \
        -extfile <(printf 'subjectAltName=%s\nbasicConstraints=CA:FALSE\n' "$2") -out "$1.pem" 2>/dev/null
    rm -f "$1.csr"
}
issue router "$san"
issue client "DNS:bftslam-client"
rm -f ca.srl
chmod 600 ./*-key.pem
echo "make-dev-certs: ca.pem, router.pem ($san), client.pem and their keys in $dir" >&2
