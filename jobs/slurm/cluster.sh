#!/usr/bin/env bash
# A real single-node Slurm on this machine, for running jobs/slurm/*.sbatch.
#
#   bash jobs/slurm/cluster.sh start    # install slurm-wlm + munge if missing, write the config, start the daemons
#   bash jobs/slurm/cluster.sh status   # daemons, sinfo, squeue
#   bash jobs/slurm/cluster.sh stop     # cancel our jobs, stop slurmd, slurmctld, munged
#   bash jobs/slurm/cluster.sh env      # print the export line clients need (SLURM_CONF)
#
# Everything (slurm.conf, state, spool, logs, pid files, the munge socket) lives
# under $BRICKCAST_SLURM_DIR (default ${TMPDIR:-/tmp}/brickcast-slurm); nothing is
# written to /etc except what the Debian packages install. Clients (sbatch,
# squeue, sinfo, srun) find the config through SLURM_CONF:
#
#   export SLURM_CONF=${TMPDIR:-/tmp}/brickcast-slurm/etc/slurm.conf
#
# The node is declared with BRICKCAST_SLURM_CPUS (default 4) CPUs even on a
# 2-core machine (SlurmdParameters=config_overrides), so that jobs of up to 4
# ranks (P=4, 2x2, 4x1) are scheduled without --overcommit. They then run
# oversubscribed, which is what the local mpirun sweeps do too.
# Daemons run as root (SlurmUser=root); process tracking is proctrack/linuxproc
# and task/none, since containers rarely give slurmd a usable cgroup tree.
set -euo pipefail

DIR="${BRICKCAST_SLURM_DIR:-${TMPDIR:-/tmp}/brickcast-slurm}"
CPUS="${BRICKCAST_SLURM_CPUS:-4}"
NODE="$(hostname -s)"
CONF="$DIR/etc/slurm.conf"
MUNGE_SOCK="$DIR/munge/munge.socket.2"
MUNGE_KEY="$DIR/munge/munge.key"

usage() { sed -n '2,22p' "$0" | sed 's/^# \{0,1\}//'; }

need_root() {
  if [ "$(id -u)" -ne 0 ]; then
    echo "error: cluster.sh starts system daemons and must run as root" >&2
    exit 1
  fi
}

install_pkgs() {
  local missing=()
  for p in slurm-wlm slurm-client slurmctld slurmd munge; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  echo "cluster.sh: installing ${missing[*]}" >&2
  # The packages' postinst scripts try to start the daemons through
  # systemd/invoke-rc.d; a policy-rc.d refusing all starts keeps them down
  # (we start our own, with our own config) for the duration of the install.
  local policy=/usr/sbin/policy-rc.d created=0
  if [ ! -e "$policy" ]; then
    printf '#!/bin/sh\nexit 101\n' > "$policy"; chmod +x "$policy"; created=1
  fi
  DEBIAN_FRONTEND=noninteractive apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" || { [ $created = 1 ] && rm -f "$policy"; exit 1; }
  [ $created = 1 ] && rm -f "$policy"
  return 0
}

write_conf() {
  mkdir -p "$DIR"/{etc,state,spool,log,run,munge}
  chmod 700 "$DIR/munge"
  cat > "$CONF" <<EOF
# Written by jobs/slurm/cluster.sh: one node ($NODE), $CPUS CPUs declared.
ClusterName=brickcast
SlurmctldHost=$NODE(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=6817
SlurmdPort=6818
AuthType=auth/munge
AuthInfo=socket=$MUNGE_SOCK
CredType=cred/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/run/slurmctld.pid
SlurmdPidFile=$DIR/run/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
# Plain srun (as in jobs/slurm.sbatch) then wires Open MPI up; with none, each
# rank would start as its own single-process run (observed).
MpiDefault=pmix
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SlurmdParameters=config_overrides
ReturnToService=2
SlurmdTimeout=300
InactiveLimit=0
KillWait=10
MinJobAge=300
# The declared CPUs may exceed the real cores (config_overrides); jobs then
# share the cores, like mpirun --oversubscribe.
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$CPUS State=UNKNOWN
PartitionName=debug Nodes=$NODE Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
}

pid_alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

start_munge() {
  if pid_alive "$DIR/run/munged.pid"; then return 0; fi
  if [ ! -s "$MUNGE_KEY" ]; then
    # A key of our own (the package's /etc/munge/munge.key is left alone).
    dd if=/dev/urandom of="$MUNGE_KEY" bs=1024 count=1 status=none
  fi
  chmod 400 "$MUNGE_KEY"
  # munged as root needs --force; the socket and key are our own.
  /usr/sbin/munged --force --key-file="$MUNGE_KEY" --socket="$MUNGE_SOCK" \
    --pid-file="$DIR/run/munged.pid" --log-file="$DIR/log/munged.log" \
    --seed-file="$DIR/munge/munged.seed"
  for _ in $(seq 50); do [ -S "$MUNGE_SOCK" ] && break; sleep 0.1; done
  munge -S "$MUNGE_SOCK" -n </dev/null | unmunge -S "$MUNGE_SOCK" >/dev/null
}

start() {
  need_root
  install_pkgs
  write_conf
  start_munge
  export SLURM_CONF="$CONF"
  pid_alive "$DIR/run/slurmctld.pid" || /usr/sbin/slurmctld -f "$CONF"
  pid_alive "$DIR/run/slurmd.pid" || /usr/sbin/slurmd -f "$CONF"
  # Wait for the node to come up idle.
  local state=""
  for _ in $(seq 60); do
    state=$(sinfo -h -N -o '%T' 2>/dev/null | head -1 || true)
    case "$state" in idle|mixed|allocated) break ;; esac
    sleep 0.5
  done
  if [ "$state" = "idle" ] || [ "$state" = "mixed" ] || [ "$state" = "allocated" ]; then
    echo "cluster.sh: slurm is up: node $NODE, $CPUS CPUs, state $state"
  else
    echo "error: node $NODE is '$state' after 30 s; see $DIR/log/slurmctld.log and slurmd.log" >&2
    status || true
    exit 1
  fi
  echo "export SLURM_CONF=$CONF"
}

stop_pidfile() {
  local name=$1 f="$DIR/run/$1.pid"
  if pid_alive "$f"; then
    local pid; pid=$(cat "$f")
    kill "$pid"
    for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$pid" 2>/dev/null; then
      echo "cluster.sh: $name ($pid) did not stop in 10 s; killing it" >&2
      kill -9 "$pid" 2>/dev/null || true
    fi
    echo "cluster.sh: stopped $name ($pid)"
  fi
  rm -f "$f"
}

stop() {
  need_root
  if [ -f "$CONF" ] && pid_alive "$DIR/run/slurmctld.pid"; then
    export SLURM_CONF="$CONF"
    # Our cluster's jobs only: this is our private controller.
    local jobs; jobs=$(squeue -h -o '%i' 2>/dev/null || true)
    if [ -n "$jobs" ]; then
      echo "cluster.sh: cancelling jobs $jobs"
      # shellcheck disable=SC2086
      scancel $jobs || true
      for _ in $(seq 30); do [ -z "$(squeue -h -o '%i' 2>/dev/null)" ] && break; sleep 1; done
    fi
  fi
  stop_pidfile slurmd
  stop_pidfile slurmctld
  stop_pidfile munged
}

status() {
  local d
  for d in munged slurmctld slurmd; do
    if pid_alive "$DIR/run/$d.pid"; then echo "$d: running (pid $(cat "$DIR/run/$d.pid"))"; else echo "$d: stopped"; fi
  done
  if [ -f "$CONF" ] && pid_alive "$DIR/run/slurmctld.pid"; then
    export SLURM_CONF="$CONF"
    sinfo -N -l || true
    squeue || true
  fi
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  status) status ;;
  restart) stop; start ;;
  env) echo "export SLURM_CONF=$CONF" ;;
  -h|--help|help) usage ;;
  *) usage; exit 2 ;;
esac
