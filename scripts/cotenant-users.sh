#!/usr/bin/env bash
# Adds the two Unix users of the hostile co-tenant tests (tests/cotenant.rs): dfalice and
# dfbob, both in the group dfshare, as the members of a research group sharing a cache
# are. Needs root; does nothing where they exist already. Run by scripts/test.sh as root.
#
#   bash scripts/cotenant-users.sh          # adds them
#   bash scripts/cotenant-users.sh remove   # removes them and their group
set -eu
if [ "$(id -u)" != 0 ]; then
    echo "cotenant: not root, cannot add users" >&2
    exit 1
fi
if [ "${1:-}" = remove ]; then
    for u in dfalice dfbob; do
        id "$u" >/dev/null 2>&1 && userdel -r "$u" 2>/dev/null
    done
    getent group dfshare >/dev/null && groupdel dfshare
    exit 0
fi
getent group dfshare >/dev/null || groupadd dfshare
for u in dfalice dfbob; do
    id "$u" >/dev/null 2>&1 || useradd --create-home --gid dfshare --shell /bin/sh "$u"
done
echo "cotenant: users dfalice and dfbob (group dfshare) ready"
