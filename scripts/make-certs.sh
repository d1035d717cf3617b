#!/usr/bin/env bash
# SM2ITH: make the TLS certificates and the user/password credentials of a secured Zenoh network.
#
#   scripts/make-certs.sh [-o OUTDIR] [-p PATH] [-d DAYS] [-H HOST]... [-f] [IDENTITY...]
#
# Writes into OUTDIR (default deploy/certs/generated, which git ignores):
#   ca.pem, ca-key.pem                    a private certificate authority (keep ca-key.pem offline)
#   router.pem, router-key.pem            the router's server certificate, CN "sm2ith-router",
#                                         valid for localhost, 127.0.0.1 and every -H host/IP
#   clients/<id>.pem, clients/<id>-key.pem   one client certificate per IDENTITY, CN = the identity
#                                         (what the router's access control matches on)
#   credentials.txt                       the router's user:password dictionary, one random
#                                         password per IDENTITY
#   clients/<id>.password                 that identity's password alone
#   zenoh/router.json5                    deploy/zenoh/secure/router.json5 with OUTDIR's paths
#   zenoh/<id>.json5, zenoh/<id>-workstation.json5
#                                         deploy/zenoh/secure/{local,workstation}.json5 filled in
#                                         for that identity (certificate, key, user, password)
#
# -p PATH: where the services will find OUTDIR, written into the rendered configs (default: OUTDIR
#   itself; e.g. -p /app/deploy/certs/generated when OUTDIR is mounted there in the containers).
# -d DAYS: validity of new certificates (default 365). -H HOST: a further DNS name or IP address the
#   router is reached at (repeatable; the workstation's configs need the robot's; remakes the
#   router certificate). -f: a new CA (every certificate is remade).
#
# IDENTITY defaults to every SM2ITH service (see DEFAULT_IDENTITIES). An identity is a
# name of [A-Za-z0-9_-]. Existing CA and router files are kept (so that certificates already
# handed out stay valid) unless -f is given; existing client files are kept too, new identities
# are added. Private keys and password files are created readable by their owner only.
#
# Needs: openssl (1.1.1 or 3.x), sed, mkdir, chmod. Keys are ECDSA P-256.
set -euo pipefail

DEFAULT_IDENTITIES=(controller driver world tracker predictor sequencer recorder viz evaluator mocap)
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
TEMPLATES="$REPO/deploy/zenoh/secure"
OUTDIR="$REPO/deploy/certs/generated"
DAYS=365
CERTS_PATH=""
HOSTS=()
FORCE=0

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; }
die() { echo "make-certs.sh: $*" >&2; exit 2; }

while getopts ":o:p:d:H:fh" opt; do
  case "$opt" in
    o) OUTDIR="$OPTARG" ;;
    p) CERTS_PATH="$OPTARG" ;;
    d) DAYS="$OPTARG" ;;
    H) HOSTS+=("$OPTARG") ;;
    f) FORCE=1 ;;
    h) usage; exit 0 ;;
    :) die "option -$OPTARG needs a value (see -h)" ;;
    *) die "unknown option -$OPTARG (see -h)" ;;
  esac
done
shift $((OPTIND - 1))
IDENTITIES=("$@")
[ ${#IDENTITIES[@]} -gt 0 ] || IDENTITIES=("${DEFAULT_IDENTITIES[@]}")

command -v openssl >/dev/null || die "openssl is not installed"
[[ "$DAYS" =~ ^[1-9][0-9]*$ ]] || die "-d DAYS must be a positive integer, got '$DAYS'"
for id in "${IDENTITIES[@]}"; do
  [[ "$id" =~ ^[A-Za-z0-9_-]+$ ]] || die "identity '$id' is invalid: use A-Z a-z 0-9 _ -"
done
for host in ${HOSTS[@]+"${HOSTS[@]}"}; do  # (this form: "set -u" with an empty array, bash 3.2)
  [[ "$host" =~ ^[A-Za-z0-9.:-]+$ ]] || die "host '$host' is invalid: a DNS name or an IP address"
done
for template in router.json5 local.json5 workstation.json5; do
  [ -f "$TEMPLATES/$template" ] || die "template $TEMPLATES/$template is missing"
done

# The paths are written into the configs with sed and into JSON strings.
check_path() {
  case "$1" in
    *'|'* | *'"'* | *'\'* | *'&'* | *$'\n'*) die "path '$1' may not contain | \" \\ & or a newline" ;;
  esac
}
check_path "$OUTDIR"; check_path "$CERTS_PATH"
mkdir -p "$OUTDIR/clients" "$OUTDIR/zenoh"
OUTDIR="$(cd "$OUTDIR" && pwd)"
CERTS_PATH="${CERTS_PATH:-$OUTDIR}"
check_path "$OUTDIR"; check_path "$CERTS_PATH"
umask 077
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

new_key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

# sign NAME_PREFIX CN EXTENSIONS: a certificate for <prefix>-key.pem signed by the CA.
sign() {
  local prefix="$1" cn="$2" ext="$3"
  new_key "$prefix-key.pem"
  openssl req -new -key "$prefix-key.pem" -subj "/O=SM2ITH/CN=$cn" -out "$WORK/req.csr"
  printf '%s\n' "$ext" > "$WORK/ext.cnf"
  openssl x509 -req -in "$WORK/req.csr" -CA "$OUTDIR/ca.pem" -CAkey "$OUTDIR/ca-key.pem" \
    -CAcreateserial -CAserial "$WORK/ca.srl" -days "$DAYS" -sha256 \
    -extfile "$WORK/ext.cnf" -out "$prefix.pem" 2>/dev/null
  chmod 644 "$prefix.pem"
}

if [ "$FORCE" = 1 ] || [ ! -f "$OUTDIR/ca.pem" ] || [ ! -f "$OUTDIR/ca-key.pem" ]; then
  new_key "$OUTDIR/ca-key.pem"
  openssl req -x509 -new -key "$OUTDIR/ca-key.pem" -sha256 -days "$DAYS" \
    -subj "/O=SM2ITH/CN=SM2ITH private CA" \
    -addext "basicConstraints=critical,CA:TRUE,pathlen:0" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -addext "subjectKeyIdentifier=hash" \
    -out "$OUTDIR/ca.pem"
  chmod 644 "$OUTDIR/ca.pem"
  rm -f "$OUTDIR/router.pem" "$OUTDIR/clients/"*.pem  # signed by a CA that no longer exists
  echo "made CA $OUTDIR/ca.pem"
fi

# (Re)made when missing or when -H names hosts: clients trust the CA, not this certificate.
if [ ! -f "$OUTDIR/router.pem" ] || [ ! -f "$OUTDIR/router-key.pem" ] || [ ${#HOSTS[@]} -gt 0 ]; then
  SAN="DNS:localhost,IP:127.0.0.1"
  for host in ${HOSTS[@]+"${HOSTS[@]}"}; do
    if [[ "$host" =~ ^[0-9.]+$ || "$host" == *:* ]]; then SAN+=",IP:$host"; else SAN+=",DNS:$host"; fi
  done
  sign "$OUTDIR/router" "sm2ith-router" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=$SAN"
  echo "made router certificate $OUTDIR/router.pem ($SAN)"
fi

# Replace the @TOKEN@ placeholders of a template; no value contains '|' (checked above; hex passwords).
render() {
  local template="$1" out="$2" id="${3:-}" password="${4:-}"
  sed -e "s|@CERTS@|$CERTS_PATH|g" -e "s|@IDENTITY@|$id|g" -e "s|@PASSWORD@|$password|g" \
    "$TEMPLATES/$template" > "$out"
}

touch "$OUTDIR/credentials.txt"
for id in "${IDENTITIES[@]}"; do
  prefix="$OUTDIR/clients/$id"
  if [ ! -f "$prefix.pem" ] || [ ! -f "$prefix-key.pem" ]; then
    sign "$prefix" "$id" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth
subjectAltName=DNS:$id"
    echo "made client certificate $prefix.pem (CN=$id)"
  fi
  if [ ! -s "$prefix.password" ]; then
    openssl rand -hex 24 > "$prefix.password"
  fi
  password="$(cat "$prefix.password")"
  grep -v "^$id:" "$OUTDIR/credentials.txt" > "$WORK/credentials.txt" || true
  echo "$id:$password" >> "$WORK/credentials.txt"
  cat "$WORK/credentials.txt" > "$OUTDIR/credentials.txt"
  render local.json5 "$OUTDIR/zenoh/$id.json5" "$id" "$password"
  render workstation.json5 "$OUTDIR/zenoh/$id-workstation.json5" "$id" "$password"
done
render router.json5 "$OUTDIR/zenoh/router.json5"
chmod 600 "$OUTDIR/credentials.txt" "$OUTDIR"/zenoh/*.json5
echo "credentials for ${IDENTITIES[*]} in $OUTDIR/credentials.txt; Zenoh configs in $OUTDIR/zenoh/"
