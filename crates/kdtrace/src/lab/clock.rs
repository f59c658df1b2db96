//! The sweep's two clocks: wall time, and the CPU time of the process's threads, which a
//! busy machine inflates far less (time spent waiting for a core is not counted).

use std::time::Instant;

/// Which clock a sweep times builds and renders with (`--clock`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Clock {
    /// Wall time: what a user waits.
    #[default]
    Wall,
    /// CPU time of all the process's threads, added up: the work done, whatever else the
    /// machine runs. On `n` busy threads it runs `n` times as fast as the wall clock.
    Cpu,
}

/// A reading of a [`Clock`].
#[derive(Clone, Copy, Debug)]
pub enum Reading {
    /// Of the wall clock.
    Wall(Instant),
    /// Of the process CPU clock, in nanoseconds.
    Cpu(u128),
}

impl Clock {
    /// The name `--clock` and the CSV use.
    pub fn name(self) -> &'static str {
        match self {
            Clock::Wall => "wall",
            Clock::Cpu => "cpu",
        }
    }

    /// The clock's time now.
    pub fn now(self) -> Reading {
        match self {
            Clock::Wall => Reading::Wall(Instant::now()),
            Clock::Cpu => Reading::Cpu(process_cpu_ns()),
        }
    }

    /// Milliseconds on this clock since `start` (taken with [`Clock::now`] of the same clock).
    pub fn ms_since(self, start: Reading) -> f64 {
        match start {
            Reading::Wall(t) => t.elapsed().as_secs_f64() * 1e3,
            Reading::Cpu(ns) => process_cpu_ns().saturating_sub(ns) as f64 / 1e6,
        }
    }
}

/// CPU time used so far by every thread of this process, in nanoseconds.
fn process_cpu_ns() -> u128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the call's whole duration, and
    // CLOCK_PROCESS_CPUTIME_ID is a clock every POSIX system the crate builds for provides.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u128 * 1_000_000_000 + ts.tv_nsec as u128
}

#[cfg(test)]
mod tests {
    use super::*;

    /// CPU time of the calling thread alone, in nanoseconds.
    fn thread_cpu_ns() -> u128 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: as in `process_cpu_ns`: `ts` is a valid, writable timespec for the call.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        assert_eq!(rc, 0);
        ts.tv_sec as u128 * 1_000_000_000 + ts.tv_nsec as u128
    }

    /// Spins until this thread has used `ms` of CPU by its own clock.
    fn spin_for_cpu_ms(ms: u128) {
        let start = thread_cpu_ns();
        let mut x = 1u64;
        while thread_cpu_ns() - start < ms * 1_000_000 {
            for _ in 0..10_000 {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        }
    }

    // The process clock must add up the work of every thread (the sweep's renders run on the
    // rayon pool, not on the thread that reads the clock). Other tests run in this process at
    // the same time and can only add to the count, so the bound below cannot fail spuriously;
    // a clock of the calling thread alone, which sleeps in `join`, would fail it.
    #[test]
    fn the_cpu_clock_counts_the_work_of_every_thread() {
        let start = Clock::Cpu.now();
        let workers: Vec<_> = (0..2)
            .map(|_| std::thread::spawn(|| spin_for_cpu_ms(30)))
            .collect();
        for w in workers {
            w.join().unwrap();
        }
        let cpu = Clock::Cpu.ms_since(start);
        assert!(
            cpu >= 60.0,
            "two threads' 30 ms each counted as {cpu} ms of CPU"
        );
        assert!(process_cpu_ns() > 0);
    }
}
