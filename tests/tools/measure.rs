//! `brickcast-measure PREFIX -- CMD ARGS...`: run CMD and record what the
//! operating system measured of it, independently of brickcast's own
//! counters, in `PREFIX.RANK` (RANK from the MPI launcher, else 0):
//!
//! * `maxrss_kb`: the child's peak resident memory (`wait4` rusage);
//! * `rchar`: bytes the kernel delivered to the child's read calls (the
//!   growth of this process's `/proc/self/io` once the child is reaped:
//!   Linux adds a reaped child's I/O to its parent's);
//! * `status`: the child's exit status.
//!
//! Used by the tests under `mpirun`, one wrapper per rank. Exits with the
//! child's code.

use std::io::Write;

fn rchar() -> u64 {
    let text = std::fs::read_to_string("/proc/self/io").unwrap_or_default();
    text.lines().find_map(|l| l.strip_prefix("rchar:").and_then(|v| v.trim().parse().ok())).unwrap_or(0)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let sep = args.iter().position(|a| a == "--");
    let (Some(prefix), Some(sep)) = (args.first(), sep) else {
        eprintln!("usage: brickcast-measure PREFIX -- CMD ARGS...");
        std::process::exit(2);
    };
    let cmd = &args[sep + 1..];
    if cmd.is_empty() {
        eprintln!("brickcast-measure: no command");
        std::process::exit(2);
    }
    let rank = ["OMPI_COMM_WORLD_RANK", "PMI_RANK", "SLURM_PROCID"]
        .iter()
        .find_map(|v| std::env::var(v).ok())
        .unwrap_or_else(|| "0".into());
    let before = rchar();
    let child = match std::process::Command::new(&cmd[0]).args(&cmd[1..]).spawn() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("brickcast-measure: cannot run {}: {e}", cmd[0]);
            std::process::exit(2);
        }
    };
    let pid = child.id() as libc::pid_t;
    let mut status: libc::c_int = 0;
    // SAFETY: plain wait4 on our own child; `ru` is written by the kernel.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut ru) };
    let after = rchar();
    let code = if r < 0 {
        127
    } else if libc::WIFEXITED(status) {
        libc::WEXITSTATUS(status)
    } else {
        128 + libc::WTERMSIG(status)
    };
    let report = format!("maxrss_kb {}\nrchar {}\nstatus {code}\n", ru.ru_maxrss, after - before);
    let path = format!("{prefix}.{rank}");
    if let Ok(mut f) = std::fs::File::create(&path) {
        let _ = f.write_all(report.as_bytes());
    }
    std::process::exit(code);
}
