#!/usr/bin/env bash
# A private CA and one certificate per router, for the TLS links between hosts.
# usage: deploy/hosts/make-certs.sh OUT_DIR NAME=HOST[,HOST...] [NAME=HOST ...]
#   e.g. deploy/hosts/make-certs.sh certs router-a=10.0.0.1 router-b=10.0.0.2
# Each certificate's common name is NAME (the access-control subject) and its subject
# alternative names are each HOST (IP or DNS; several for a router reached on several
# addresses), localhost and 127.0.0.1. An existing OUT_DIR/ca.pem is reused.
set -euo pipefail
out=$1; shift
mkdir -p "$out"
if [ ! -f "$out/ca.pem" ]; then
  openssl req -x509 -newkey rsa:2048 -nodes -days 825 -subj "/CN=enslsr-ca" \
    -keyout "$out/ca.key" -out "$out/ca.pem" 2>/dev/null
fi
for spec in "$@"; do
  name=${spec%%=*}; hosts=${spec#*=}; san=""
  IFS=, read -ra list <<< "$hosts"
  for host in "${list[@]}"; do
    if [[ $host =~ ^[0-9.]+$ ]]; then san="${san}IP:$host,"; else san="${san}DNS:$host,"; fi
  done
  openssl req -newkey rsa:2048 -nodes -subj "/CN=$name" \
    -keyout "$out/$name.key" -out "$out/$name.csr" 2>/dev/null
  printf "subjectAltName=%sDNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth,clientAuth\n" \
    "$san" > "$out/$name.ext"
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" \
    -CAcreateserial -days 825 -extfile "$out/$name.ext" -out "$out/$name.pem" 2>/dev/null
  rm -f "$out/$name.csr" "$out/$name.ext"
done
chmod 600 "$out"/*.key
