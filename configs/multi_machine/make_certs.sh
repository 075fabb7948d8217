#!/bin/sh
# Certificates and passwords for a session across machines (README.md): a private CA, the
# router's certificate (for the names and addresses the hosts reach it by), one client
# certificate per host (its common name is the host's name in the router's access-control
# list), one password per host and the router's dictionary of them.
#
#   configs/multi_machine/make_certs.sh DIR [ROUTER_NAME_OR_IP...]
#   configs/multi_machine/make_certs.sh configs/multi_machine/secrets robot.local 192.168.1.10
#
# localhost and 127.0.0.1 are always in the router's certificate (the robot's own launcher
# joins the router there). Needs openssl; makes DIR private (0700), keys and passwords 0600.
set -eu
[ $# -ge 1 ] || { echo "usage: $0 DIR [ROUTER_NAME_OR_IP...]" >&2; exit 2; }
dir=$1; shift
days=${VMRT_CERT_DAYS:-365}
umask 077
mkdir -p "$dir"
chmod 700 "$dir"
san="DNS:localhost,IP:127.0.0.1"
for name in "$@"; do
  case $name in
    *[!0-9.]*) case $name in *:*) san="$san,IP:$name" ;; *) san="$san,DNS:$name" ;; esac ;;
    *) san="$san,IP:$name" ;;
  esac
done
ec="-newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes"
openssl req -x509 $ec -keyout "$dir/ca-key.pem" -out "$dir/ca.pem" -days "$days" -subj "/CN=vmrt session CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
sign() {  # sign NAME EXTENDED_KEY_USAGE SUBJECT_ALT_NAMES
  openssl req $ec -keyout "$dir/$1-key.pem" -out "$dir/$1.csr" -subj "/CN=$1" 2>/dev/null
  printf 'basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=%s\nsubjectAltName=%s\n' \
    "$2" "$3" > "$dir/$1.ext"
  openssl x509 -req -in "$dir/$1.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca-key.pem" -CAcreateserial \
    -out "$dir/$1.pem" -days "$days" -extfile "$dir/$1.ext" 2>/dev/null
  rm -f "$dir/$1.csr" "$dir/$1.ext"
}
sign router serverAuth "$san"
: > "$dir/router.passwords"
for host in robot workstation; do
  sign "$host" clientAuth "DNS:$host"
  printf '%s:%s\n' "$host" "$(openssl rand -hex 24)" > "$dir/$host.credentials"
  cat "$dir/$host.credentials" >> "$dir/router.passwords"
done
rm -f "$dir/ca.srl"
chmod 644 "$dir"/*.pem
chmod 600 "$dir"/*-key.pem "$dir"/*.credentials "$dir/router.passwords"
echo "made in $dir: ca.pem (ca-key.pem: keep it off the hosts), router.pem + router-key.pem + router.passwords" \
  "(router), robot.pem + robot-key.pem + robot.credentials (robot), workstation.pem + workstation-key.pem +" \
  "workstation.credentials (workstation)"
