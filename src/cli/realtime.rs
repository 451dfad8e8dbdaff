//! The real-time options of `cmws stream` and `cmws dm`, as milk's processes offer them: every
//! thread under `SCHED_FIFO` at a priority, pinned to a CPU set, and the process's memory
//! locked. Applied to every thread the process has (each task of `/proc/self/task`, the
//! thread pool's included); threads started later inherit them from their creator. Where the
//! system does not allow one (no `CAP_SYS_NICE`, `ulimit -r` or `ulimit -l` too low, a CPU
//! outside the process's set), the command is refused with a message naming the flag, the
//! value and the system's reason, before any frame is read.

use super::UsageError;
use clap::Args;

#[derive(Debug, Args, Default, Clone)]
pub struct RealTimeArgs {
    /// Run every thread under SCHED_FIFO at this priority (1-99), as `chrt -f` does: a
    /// frame is then reduced as soon as it is posted, whatever else loads the cores (needs
    /// root, CAP_SYS_NICE or `ulimit -r` of at least this).
    #[arg(long, value_name = "1-99")]
    rt_priority: Option<i32>,
    /// Pin every thread to these CPUs, a list such as `1` or `0,2-3` (as `taskset -c`).
    #[arg(long, value_name = "LIST")]
    cpus: Option<String>,
    /// Lock the process's memory (`mlockall`, now and future): no page is swapped out or
    /// faulted in mid-frame (needs root, CAP_IPC_LOCK or a large enough `ulimit -l`).
    #[arg(long)]
    lock_memory: bool,
}

impl RealTimeArgs {
    /// Applies the options; returns what was applied, for the log (nothing when none asked).
    pub fn apply(&self) -> Result<Option<String>, UsageError> {
        let mut done = Vec::new();
        if let Some(list) = &self.cpus {
            let cpus = parse_cpus(list)?;
            pin(&cpus).map_err(|e| refused("--cpus", list, &e, "a CPU of the process's set"))?;
            done.push(format!("CPUs {list}"));
        }
        if let Some(p) = self.rt_priority {
            if !(1..=99).contains(&p) {
                return Err(UsageError(format!(
                    "--rt-priority {p}: a SCHED_FIFO priority is 1 to 99"
                )));
            }
            let threads = fifo(p).map_err(|e| {
                refused(
                    "--rt-priority",
                    &p.to_string(),
                    &e,
                    "root, CAP_SYS_NICE, or `ulimit -r` of at least the priority",
                )
            })?;
            done.push(format!("SCHED_FIFO {p} on {threads} thread(s)"));
        }
        if self.lock_memory {
            // with a finite `ulimit -l`, locking future pages would make a later allocation
            // fail mid-run (an abort), not now: refuse unless root or unlimited
            let mut limit = libc::rlimit {
                rlim_cur: 0,
                rlim_max: 0,
            };
            // SAFETY: getrlimit fills the struct; geteuid takes nothing
            let unlimited = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut limit) } == 0
                && limit.rlim_cur == libc::RLIM_INFINITY;
            if !unlimited && unsafe { libc::geteuid() } != 0 {
                return Err(UsageError(format!(
                    "--lock-memory: `ulimit -l` is {} kB; locking a stream's memory needs it unlimited (`ulimit -l unlimited`, or limits.conf's memlock) or root",
                    limit.rlim_cur / 1024
                )));
            }
            // SAFETY: mlockall takes flags only
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
                let e = std::io::Error::last_os_error();
                return Err(refused(
                    "--lock-memory",
                    "",
                    &e,
                    "root, CAP_IPC_LOCK, or a larger `ulimit -l`",
                ));
            }
            done.push("memory locked".into());
        }
        Ok((!done.is_empty()).then(|| done.join(", ")))
    }
}

fn refused(flag: &str, value: &str, e: &std::io::Error, needs: &str) -> UsageError {
    let flag = if value.is_empty() {
        flag.to_string()
    } else {
        format!("{flag} {value}")
    };
    UsageError(format!(
        "{flag}: the system refused it ({e}); it needs {needs}"
    ))
}

/// `0,2-3` as CPU numbers, each one this process may run on.
fn parse_cpus(list: &str) -> Result<Vec<usize>, UsageError> {
    let bad = |why: String| UsageError(format!("--cpus {list:?}: {why}"));
    let allowed = allowed_cpus();
    let mut cpus = Vec::new();
    for part in list.split(',') {
        let number = |s: &str| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| bad(format!("{s:?} is not a CPU number (a list is `0,2-3`)")))
        };
        let (from, to) = match part.split_once('-') {
            Some((a, b)) => (number(a)?, number(b)?),
            None => (number(part)?, number(part)?),
        };
        if from > to {
            return Err(bad(format!("the range {part} runs backwards")));
        }
        for cpu in from..=to {
            if !allowed.contains(&cpu) {
                return Err(bad(format!(
                    "CPU {cpu} is not among this process's CPUs ({})",
                    ranges(&allowed)
                )));
            }
            cpus.push(cpu);
        }
    }
    Ok(cpus)
}

/// The CPUs the process may run on now.
fn allowed_cpus() -> Vec<usize> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set, filled in by the call
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let size = std::mem::size_of::<libc::cpu_set_t>();
    if unsafe { libc::sched_getaffinity(0, size, &mut set) } != 0 {
        return Vec::new();
    }
    (0..libc::CPU_SETSIZE as usize)
        .filter(|&c| unsafe { libc::CPU_ISSET(c, &set) })
        .collect()
}

/// `[0, 1, 2, 5]` as `0-2,5`.
fn ranges(cpus: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            cpus[i].to_string()
        } else {
            format!("{}-{}", cpus[i], cpus[j])
        });
        i = j + 1;
    }
    out.join(",")
}

/// The thread ids of this process.
fn threads() -> std::io::Result<Vec<libc::pid_t>> {
    let mut tids = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task")? {
        if let Some(tid) = entry?.file_name().to_str().and_then(|s| s.parse().ok()) {
            tids.push(tid);
        }
    }
    tids.sort_unstable();
    Ok(tids)
}

/// Every thread pinned to `cpus`.
fn pin(cpus: &[usize]) -> std::io::Result<()> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET stays within CPU_SETSIZE,
    // which `parse_cpus` checked every number against
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    for &c in cpus {
        unsafe { libc::CPU_SET(c, &mut set) };
    }
    for tid in threads()? {
        let size = std::mem::size_of::<libc::cpu_set_t>();
        if unsafe { libc::sched_setaffinity(tid, size, &set) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Every thread under SCHED_FIFO at `priority`; returns how many.
fn fifo(priority: i32) -> std::io::Result<usize> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    let tids = threads()?;
    for &tid in &tids {
        // SAFETY: a valid thread id of this process and a sched_param on the stack
        if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(tids.len())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_are_read_as_taskset_reads_them_and_unknown_cpus_are_named() {
        let allowed = allowed_cpus();
        assert!(!allowed.is_empty());
        let first = allowed[0];
        assert_eq!(parse_cpus(&first.to_string()).unwrap(), vec![first]);
        assert_eq!(ranges(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        let e = parse_cpus("4096").unwrap_err().0;
        assert!(
            e.contains("CPU 4096 is not among") && e.contains(&ranges(&allowed)),
            "{e}"
        );
        let e = parse_cpus("0,x").unwrap_err().0;
        assert!(e.contains("\"x\" is not a CPU number"), "{e}");
        assert!(parse_cpus("3-1").unwrap_err().0.contains("runs backwards"));
    }
}
