#!/bin/bash
# A one-node SLURM cluster on this machine (Debian's slurm-wlm and munge), for testing the
# batch scripts in runs/cluster/ against a real scheduler. Everything (configuration, munge
# key and socket, state, spool, logs, pid files) lives in one directory; nothing in /etc
# or /var is used, so it neither needs nor disturbs a system SLURM. As root:
#     runs/cluster/localhost/cluster.sh run -- COMMAND ...   # start, run COMMAND, stop
#     runs/cluster/localhost/cluster.sh start DIR            # start into a new DIR
#     export SLURM_CONF=DIR/slurm.conf                       # then sbatch, squeue, ...
#     runs/cluster/localhost/cluster.sh stop DIR             # cancel the jobs, stop
#     runs/cluster/localhost/cluster.sh install              # apt-get slurm-wlm munge
# "run" makes a temporary DIR, exports SLURM_CONF and PNM_SLURM_LOCALHOST=DIR to COMMAND,
# and stops the daemons and removes DIR when COMMAND ends, fails or is interrupted (Ctrl-C)
# (PNM_SLURM_KEEP=1 keeps DIR, with the daemons' logs). "stop" cancels every job, waits
# for the job steps to end, then stops slurmd, slurmctld and munged by their pid files.
# The node is this host as "localhost" (127.0.0.1) with the CPUs slurmd detects; jobs run
# as root (SlurmUser=root), tracked by proctrack/linuxproc (no cgroups needed).
set -uo pipefail

PACKAGES=(slurm-wlm munge)
# Seconds to wait for the node to be idle, for jobs to end, for a daemon to exit.
START_TIMEOUT_S=${PNM_SLURM_START_TIMEOUT_S:-90}
STOP_TIMEOUT_S=${PNM_SLURM_STOP_TIMEOUT_S:-60}

die() { echo "cluster.sh: error: $*" >&2; exit 1; }
log() { echo "cluster.sh: $*" >&2; }

install_packages() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null &&
            command -v munged >/dev/null && command -v sbatch >/dev/null; then
        return 0
    fi
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
        die "slurm-wlm and munge are not installed: apt-get install ${PACKAGES[*]} (as root)"
    fi
    log "installing ${PACKAGES[*]}"
    # Debian's packages would start the system daemons where services may start; those
    # use /etc/slurm (empty here) and are not the ones this script runs.
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        "${PACKAGES[@]}" >/dev/null ||
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
              --no-install-recommends "${PACKAGES[@]}" >/dev/null; } ||
        die "apt-get install ${PACKAGES[*]} failed"
}

# Two free TCP ports for slurmctld and slurmd, so that this cluster does not collide with
# a system SLURM (6817, 6818) or with another instance of this script.
free_ports() {
    python3 - <<'EOF'
import socket
socks = [socket.socket() for _ in range(2)]
for s in socks:
    s.bind(("127.0.0.1", 0))
print(" ".join(str(s.getsockname()[1]) for s in socks))
EOF
}

pid_of() {  # pid_of FILE: the pid in FILE if that process is alive
    local pid
    [ -r "$1" ] || return 1
    read -r pid < "$1" || return 1
    [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null && echo "$pid"
}

write_config() {  # write_config DIR
    local dir=$1 ports cpus node_line
    read -r -a ports <<< "$(free_ports)" || die "no free ports"
    # The hardware as slurmd sees it, so the node is not drained for a mismatch.
    node_line=$(slurmd -C | head -n 1) || die "slurmd -C failed"
    cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<< "$node_line")
    node_line=$(sed 's/^NodeName=[^ ]*//; s/RealMemory=[0-9]*//' <<< "$node_line")
    mkdir -p "$dir"/{state,spool,munge,run,log} || die "cannot create $dir"
    # munged wants its socket's directories searchable by all and its key private.
    chmod 755 "$dir" "$dir/run" || die "cannot chmod $dir"
    chmod 700 "$dir/munge" || die "cannot chmod $dir/munge"
    cat > "$dir/slurm.conf" <<EOF
# One-node SLURM for tests, written by runs/cluster/localhost/cluster.sh.
ClusterName=pnmlocal
SlurmctldHost=localhost
SlurmctldPort=${ports[0]}
SlurmdPort=${ports[1]}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# A requeued job waits cred_expire + 1 s before it may start again: SLURM's default 120 s
# would make every link of a test chain wait two minutes.
AuthInfo=socket=$dir/run/munge.socket,cred_expire=${PNM_SLURM_CRED_EXPIRE_S:-10}
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# No cgroups: processes tracked by their parent pids, tasks not bound.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
# Every finished job (id, state, exit code) is also appended here.
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/log/jobcomp.txt
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
# Start pending jobs within seconds (SLURM's main loop runs every 60 s, backfill every 30 s).
SchedulerParameters=sched_interval=2,bf_interval=2
MpiDefault=none
ReturnToService=2
MailProg=/bin/true
# Finished jobs stay visible to scontrol for an hour (tests read their exit codes).
MinJobAge=3600
# Seconds between the time limit's SIGTERM and SIGKILL (SLURM's default).
KillWait=30
InactiveLimit=0
NodeName=localhost NodeAddr=127.0.0.1 NodeHostname=localhost $node_line State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
    echo "$cpus" > "$dir/cpus"
}

# launch NAME PIDFILE COMMAND...: start a daemon (it forks) and wait for its pid file. A
# marker first, so that a stop interrupting the start waits for the pid file too.
launch() {
    local name=$1 pidfile=$2 deadline
    shift 2
    : > "$pidfile.launched"
    "$@" || die "$name did not start (logs in $(dirname "$SLURM_CONF")/log)"
    deadline=$((SECONDS + START_TIMEOUT_S))
    until pid_of "$pidfile" >/dev/null; do
        [ "$SECONDS" -lt "$deadline" ] || die "$name wrote no pid file $pidfile"
        sleep 0.1
    done
}

start() {  # start DIR
    local dir=$1 state deadline
    [ "$(id -u)" = 0 ] || die "run as root (SlurmUser=root: the daemons and jobs run as root)"
    [ -e "$dir/slurm.conf" ] && die "$dir already has a cluster (stop it first)"
    install_packages
    dir=$(mkdir -p "$dir" && cd "$dir" && pwd) || die "cannot create $dir"
    write_config "$dir"
    export SLURM_CONF=$dir/slurm.conf
    dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none ||
        die "cannot write the munge key"
    chmod 400 "$dir/munge/munge.key" || die "cannot chmod the munge key"
    launch munged "$dir/run/munged.pid" munged --socket="$dir/run/munge.socket" \
        --key-file="$dir/munge/munge.key" --pid-file="$dir/run/munged.pid" \
        --log-file="$dir/log/munged.log" --seed-file="$dir/munge/munged.seed"
    launch slurmctld "$dir/slurmctld.pid" slurmctld -f "$SLURM_CONF"
    launch slurmd "$dir/slurmd.pid" slurmd -f "$SLURM_CONF" -N localhost
    deadline=$((SECONDS + START_TIMEOUT_S))
    while :; do
        state=$(sinfo -h -N -o %t 2>/dev/null | head -n 1)
        [ "$state" = idle ] && break
        if [ "$SECONDS" -ge "$deadline" ]; then
            tail -n 20 "$dir"/log/*.log >&2
            die "the node is '${state:-not answering}' after $START_TIMEOUT_S s, not idle"
        fi
        sleep 0.5
    done
    log "SLURM $(sinfo --version | cut -d' ' -f2) up in $dir: node localhost idle," \
        "$(cat "$dir/cpus") CPUs; export SLURM_CONF=$SLURM_CONF"
}

stop_daemon() {  # stop_daemon NAME PIDFILE: SIGTERM, then SIGKILL after STOP_TIMEOUT_S
    local name=$1 pid deadline=$((SECONDS + 10))
    # Launched but no pid file yet (a start interrupted): give the daemon a moment.
    while [ -e "$2.launched" ] && [ ! -s "$2" ] && [ "$SECONDS" -lt "$deadline" ]; do
        sleep 0.2
    done
    pid=$(pid_of "$2") || return 0
    kill -TERM "$pid" 2>/dev/null
    deadline=$((SECONDS + STOP_TIMEOUT_S))
    while kill -0 "$pid" 2>/dev/null; do
        if [ "$SECONDS" -ge "$deadline" ]; then
            log "$name (pid $pid) did not stop on SIGTERM: SIGKILL"
            kill -KILL "$pid" 2>/dev/null
            break
        fi
        sleep 0.2
    done
}

stop() {  # stop DIR
    local dir=$1 deadline jobs
    [ -e "$dir/slurm.conf" ] || { log "no cluster in $dir"; return 0; }
    export SLURM_CONF=$dir/slurm.conf
    # Jobs first: their steps (slurmstepd and the tasks) would outlive slurmd.
    if pid_of "$dir/slurmctld.pid" >/dev/null; then
        # (Jobs that are only completing need no scancel; they are waited for below.)
        jobs=$(squeue -h -t PENDING,RUNNING,SUSPENDED,CONFIGURING -o %i 2>/dev/null)
        if [ -n "$jobs" ]; then
            log "cancelling the jobs left: $(echo "$jobs" | tr '\n' ' ')"
            echo "$jobs" | xargs -r scancel 2>/dev/null
        fi
        deadline=$((SECONDS + STOP_TIMEOUT_S))
        # A step's socket in the spool directory exists while its slurmstepd runs.
        while [ -n "$(squeue -h -o %i 2>/dev/null)" ] ||
                compgen -G "$dir/spool/localhost_*" >/dev/null; do
            if [ "$SECONDS" -ge "$deadline" ]; then
                log "jobs still running after $STOP_TIMEOUT_S s: stopping the daemons anyway"
                break
            fi
            sleep 0.5
        done
    fi
    stop_daemon slurmd "$dir/slurmd.pid"
    stop_daemon slurmctld "$dir/slurmctld.pid"
    stop_daemon munged "$dir/run/munged.pid"
}

run() {  # run COMMAND...: start in a temporary directory, run COMMAND, stop
    local dir status
    dir=$(mktemp -d "${TMPDIR:-/tmp}/pnm-slurm.XXXXXX") || die "mktemp failed"
    # Stop on any exit: COMMAND done or failed, start failed, Ctrl-C or SIGTERM.
    # shellcheck disable=SC2064  # expand dir now
    trap "stop '$dir'; if [ '${PNM_SLURM_KEEP:-0}' = 1 ]; then log 'kept $dir'; \
          else rm -rf '$dir'; fi" EXIT
    trap 'exit 130' INT
    trap 'exit 143' TERM
    ( start "$dir" ) || exit 1
    SLURM_CONF=$dir/slurm.conf PNM_SLURM_LOCALHOST=$dir "$@"
    status=$?
    if [ "$status" -ne 0 ]; then
        log "'$*' exited $status; the daemons' logs (end):"
        tail -n 15 "$dir"/log/slurmctld.log "$dir"/log/slurmd.log >&2
    fi
    exit "$status"
}

case ${1:-} in
    install) install_packages ;;
    start) [ $# = 2 ] || die "usage: $0 start DIR"
           # A failed start stops whatever it had started.
           ( start "$2" ) || { stop "$2"; exit 1; } ;;
    stop) [ $# = 2 ] || die "usage: $0 stop DIR"; stop "$2" ;;
    run) shift; [ "${1:-}" = -- ] && shift
         [ $# -ge 1 ] || die "usage: $0 run -- COMMAND ..."; run "$@" ;;
    *) die "usage: $0 install | start DIR | stop DIR | run -- COMMAND ..." ;;
esac
