#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, from Debian's packages, for the
# real `sbatch` test of deploy/slurm/tolman.sbatch (deploy/tests/slurm.rs
# runs it when `sinfo` answers). Needs root; idempotent; leaves munged,
# slurmctld and slurmd running in the background.
#
#   sudo deploy/slurm/ci-setup.sh         # then: sinfo; sbatch ...
#
# No cgroups, no accounting: proctrack/linuxproc and task/none, so it runs
# in containers and VMs without systemd.
set -euo pipefail

if [ "$(id -u)" != 0 ]; then
  echo "ci-setup.sh: run as root (it installs packages and starts daemons)" >&2
  exit 1
fi

if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q --no-install-recommends slurmd slurmctld slurm-client munge shellcheck
fi

# munge: the key the package made (or a new one), then the daemon.
install -d -o munge -g munge -m 0700 /etc/munge /var/lib/munge /var/log/munge
install -d -o munge -g munge -m 0755 /run/munge
if [ ! -s /etc/munge/munge.key ]; then
  dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
  chown munge:munge /etc/munge/munge.key
  chmod 0400 /etc/munge/munge.key
fi
if ! munge -n >/dev/null 2>&1; then
  runuser -u munge -- /usr/sbin/munged
fi

# slurm.conf for this one node, with what slurmd sees of the hardware.
node=$(hostname -s)
hw=$(slurmd -C | head -n 1 | sed 's/^NodeName=[^ ]* //')
install -d -m 0755 /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
cat >/etc/slurm/slurm.conf <<EOF
ClusterName=tolman-ci
SlurmctldHost=$node
AuthType=auth/munge
SlurmUser=root
SlurmdUser=root
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
NodeName=$node NodeAddr=127.0.0.1 $hw State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF

pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd

# Wait for the node to come up (idle) before jobs are submitted.
for _ in $(seq 1 30); do
  if sinfo -h -N -o '%T' 2>/dev/null | grep -qx idle; then
    sinfo
    exit 0
  fi
  sleep 1
done
echo "ci-setup.sh: the Slurm node did not become idle; see /var/log/slurm/" >&2
sinfo -N -l >&2 || true
exit 1
