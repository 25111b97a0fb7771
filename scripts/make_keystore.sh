#!/usr/bin/env bash
# Makes an SROS2 keystore with openssl, in the layout `ros2 security create_keystore` /
# `create_enclave` write and rcl reads (ROS_SECURITY_KEYSTORE):
#
#   KEYSTORE/public/ca.cert.pem            the CA certificate (identity and permissions CA)
#   KEYSTORE/private/ca.key.pem            its key (keep it off the cameras)
#   KEYSTORE/enclaves/governance.{xml,p7s} the domain's rules, signed by the CA
#   KEYSTORE/enclaves/<enclave>/           one folder per enclave (`--ros-args --enclave`):
#       identity_ca.cert.pem permissions_ca.cert.pem governance.p7s
#       cert.pem key.pem                   the enclave's identity (CN=<enclave>), signed by the CA
#       permissions.{xml,p7s}              what it may publish and subscribe, signed by the CA
#
# Usage: scripts/make_keystore.sh KEYSTORE ENCLAVE [ENCLAVE...]
#   e.g. scripts/make_keystore.sh ~/sros2_keystore /bevheight /player
# An existing CA in KEYSTORE is reused, so enclaves can be added later. Governance: only
# authenticated participants join; discovery and liveliness encrypted; every message signed;
# every topic under read and write access control, each submessage (header and payload)
# encrypted (metadata_protection_kind ENCRYPT). SROS2's default also encrypts the payload on
# its own (data_protection_kind ENCRYPT); RustDDS 0.15.1 then fails on fragmented samples
# (images: "DataFrag serializedData length … exceeds fragmentsInSubmessage"), so that layer is
# NONE here, the submessage encryption around it stays. Permissions allow every topic on
# domains 0–232 (narrow them in permissions.xml and re-sign with the CA as this script does).
set -euo pipefail

if [[ $# -lt 2 ]]; then
  echo "usage: $0 KEYSTORE ENCLAVE [ENCLAVE...]   (enclaves are absolute names: /bevheight)" >&2
  exit 2
fi
command -v openssl >/dev/null || { echo "$0: openssl is not installed" >&2; exit 1; }

keystore=$1
shift
days=3650
mkdir -p "$keystore/public" "$keystore/private" "$keystore/enclaves"
ca_cert=$keystore/public/ca.cert.pem
ca_key=$keystore/private/ca.key.pem

if [[ ! -f $ca_cert || ! -f $ca_key ]]; then
  openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$ca_key" -out "$ca_cert" -days "$days" -subj "/CN=sros2CA" 2>/dev/null
  chmod 600 "$ca_key"
fi
ln -sf ca.cert.pem "$keystore/public/identity_ca.cert.pem"
ln -sf ca.cert.pem "$keystore/public/permissions_ca.cert.pem"

sign() { # sign IN.xml OUT.p7s
  openssl smime -sign -text -in "$1" -out "$2" -signer "$ca_cert" -inkey "$ca_key"
}

governance=$keystore/enclaves/governance.xml
if [[ ! -f $keystore/enclaves/governance.p7s ]]; then
  cat >"$governance" <<'XML'
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-Security/20170901/omg_shared_ca_governance.xsd">
    <domain_access_rules>
        <domain_rule>
            <domains>
                <id_range>
                    <min>0</min>
                    <max>232</max>
                </id_range>
            </domains>
            <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
            <enable_join_access_control>true</enable_join_access_control>
            <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
            <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
            <rtps_protection_kind>SIGN</rtps_protection_kind>
            <topic_access_rules>
                <topic_rule>
                    <topic_expression>*</topic_expression>
                    <enable_discovery_protection>true</enable_discovery_protection>
                    <enable_liveliness_protection>true</enable_liveliness_protection>
                    <enable_read_access_control>true</enable_read_access_control>
                    <enable_write_access_control>true</enable_write_access_control>
                    <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
                    <data_protection_kind>NONE</data_protection_kind>
                </topic_rule>
            </topic_access_rules>
        </domain_rule>
    </domain_access_rules>
</dds>
XML
  sign "$governance" "$keystore/enclaves/governance.p7s"
fi

for enclave in "$@"; do
  if [[ $enclave != /* || $enclave == *..* ]]; then
    echo "$0: enclave $enclave must be an absolute name such as /bevheight" >&2
    exit 2
  fi
  dir=$keystore/enclaves/${enclave#/}
  mkdir -p "$dir"
  # The subject's CN is the enclave name; "/" is escaped for openssl's -subj syntax.
  openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes \
    -keyout "$dir/key.pem" -out "$dir/req.pem" -subj "/CN=${enclave//\//\\/}" 2>/dev/null
  chmod 600 "$dir/key.pem"
  openssl x509 -req -in "$dir/req.pem" -CA "$ca_cert" -CAkey "$ca_key" -days "$days" \
    -set_serial "0x$(openssl rand -hex 8)" -out "$dir/cert.pem" 2>/dev/null
  rm -f "$dir/req.pem"
  cp "$ca_cert" "$dir/identity_ca.cert.pem"
  cp "$ca_cert" "$dir/permissions_ca.cert.pem"
  cp "$keystore/enclaves/governance.p7s" "$dir/governance.p7s"
  not_before=$(date -u +%Y-%m-%dT%H:%M:%S -d '-1 day')
  not_after=$(date -u +%Y-%m-%dT%H:%M:%S -d "+$days days")
  cat >"$dir/permissions.xml" <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
    xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-Security/20170901/omg_shared_ca_permissions.xsd">
    <permissions>
        <grant name="$enclave">
            <subject_name>CN=$enclave</subject_name>
            <validity>
                <not_before>$not_before</not_before>
                <not_after>$not_after</not_after>
            </validity>
            <allow_rule>
                <domains>
                    <id_range>
                        <min>0</min>
                        <max>232</max>
                    </id_range>
                </domains>
                <publish>
                    <topics>
                        <topic>*</topic>
                    </topics>
                </publish>
                <subscribe>
                    <topics>
                        <topic>*</topic>
                    </topics>
                </subscribe>
            </allow_rule>
            <default>DENY</default>
        </grant>
    </permissions>
</dds>
XML
  sign "$dir/permissions.xml" "$dir/permissions.p7s"
  echo "$dir"
done
