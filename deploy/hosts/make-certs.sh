#!/usr/bin/env bash
# A private CA and one certificate per router, for the TLS links between hosts.
# usage: deploy/hosts/make-certs.sh OUT_DIR NAME=HOST [NAME=HOST ...]
#   e.g. deploy/hosts/make-certs.sh certs router-a=10.0.0.1 router-b=10.0.0.2
# Each certificate's common name is NAME (the access-control subject) and its subject
# alternative names are HOST (IP or DNS), localhost and 127.0.0.1.
set -euo pipefail
out=$1; shift
mkdir -p "$out"
if [ ! -f "$out/ca.pem" ]; then
  openssl req -x509 -newkey rsa:2048 -nodes -days 825 -subj "/CN=enslsr-ca" \
    -keyout "$out/ca.key" -out "$out/ca.pem" 2>/dev/null
fi
for spec in "$@"; do
  name=${spec%%=*}; host=${spec#*=}
  if [[ $host =~ ^[0-9.]+$ ]]; then san="IP:$host"; else san="DNS:$host"; fi
  openssl req -newkey rsa:2048 -nodes -subj "/CN=$name" \
    -keyout "$out/$name.key" -out "$out/$name.csr" 2>/dev/null
  printf "subjectAltName=%s,DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n" \
    "$san" > "$out/$name.ext"
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
    -CAcreateserial -days 825 -extfile "$out/$name.ext" -out "$out/$name.pem" 2>/dev/null
  rm -f "$out/$name.csr" "$out/$name.ext"
done
chmod 600 "$out"/*.key
