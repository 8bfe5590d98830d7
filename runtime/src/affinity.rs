//! CPU affinity for executors (Linux): which CPUs a process may use, pinning a thread or a process to
//! one CPU, and which CPU a thread or process is (or was last) running on. Executors pin; stages never
//! know.

use std::io;

/// The CPUs the calling thread may run on, ascending.
pub fn allowed_cpus() -> io::Result<Vec<usize>> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity writes at most its size.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    if unsafe { libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) } != 0 {
        return Err(io::Error::last_os_error());
    }
    let max = 8 * core::mem::size_of::<libc::cpu_set_t>();
    // SAFETY: CPU_ISSET reads the set for an index below its capacity.
    Ok((0..max).filter(|&c| unsafe { libc::CPU_ISSET(c, &set) }).collect())
}

/// Pins `pid` (0: the calling thread; else a process, all of whose later threads inherit it) to
/// `cpu` alone.
pub fn pin(pid: u32, cpu: usize) -> io::Result<()> {
    pin_set(pid, &[cpu])
}

/// Lets `pid` (as for [`pin`]) run on `cpus` only (e.g. [`allowed_cpus`] saved before pinning, to
/// undo it).
pub fn pin_set(pid: u32, cpus: &[usize]) -> io::Result<()> {
    let pid = libc::pid_t::try_from(pid).map_err(|_| io::Error::other("pid out of range"))?;
    // SAFETY: a zeroed cpu_set_t is a valid empty set.
    let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
    for &cpu in cpus {
        if cpu >= 8 * core::mem::size_of::<libc::cpu_set_t>() {
            return Err(io::Error::other(format!("cpu {cpu} out of range")));
        }
        // SAFETY: CPU_SET writes an index below the set's capacity.
        unsafe { libc::CPU_SET(cpu, &mut set) };
    }
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    if unsafe { libc::sched_setaffinity(pid, core::mem::size_of::<libc::cpu_set_t>(), &set) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The CPU the calling thread is running on.
pub fn current_cpu() -> Option<usize> {
    // SAFETY: sched_getcpu has no preconditions.
    usize::try_from(unsafe { libc::sched_getcpu() }).ok()
}

/// The CPU process `pid` last ran on (field 39 of `/proc/<pid>/stat`), `None` once it is gone.
pub fn last_cpu_of(pid: u32) -> Option<usize> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // pid (comm) state ppid ...: comm may hold spaces, so count fields after the last ')'; the
    // processor is field 39, the 37th after the comm.
    stat.rsplit_once(')')?.1.split_whitespace().nth(36)?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_pinned_to_a_cpu_runs_there_and_a_process_reports_its_cpu() {
        let cpus = allowed_cpus().unwrap();
        assert!(!cpus.is_empty());
        let last = *cpus.last().unwrap();
        let all = cpus.clone();
        let t = std::thread::spawn(move || {
            pin(0, last).unwrap();
            let seen: Vec<_> = (0..1000).map(|_| current_cpu()).collect();
            let pinned = allowed_cpus().unwrap();
            pin_set(0, &all).unwrap();
            (pinned, seen, allowed_cpus().unwrap())
        });
        let (pinned, seen, restored) = t.join().unwrap();
        assert_eq!(pinned, vec![last]);
        assert_eq!(restored, cpus);
        assert!(seen.iter().all(|c| *c == Some(last)), "{seen:?}");
        // This process's own last CPU is one it may use.
        let me = last_cpu_of(std::process::id()).unwrap();
        assert!(cpus.contains(&me), "{me} not in {cpus:?}");
        assert!(pin(0, 100_000).is_err());
    }
}
