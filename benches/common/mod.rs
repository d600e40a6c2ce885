//! Timing helpers shared by the bench binaries: CPU time of the calling thread, so that the
//! figures hold on a machine shared with other jobs.

#![allow(dead_code)] // each bench uses the part it needs

/// CPU seconds the calling thread has run (NaN where it is not available), from
/// clock_gettime(CLOCK_THREAD_CPUTIME_ID), which brings the kernel's count up to date when
/// read. Not /proc/thread-self/schedstat: for a running thread that is updated only at the
/// scheduler tick (4 ms at HZ = 250), which made 12 ms runs read as multiples of 4 ms.
pub fn thread_cpu_s() -> f64 {
    #[cfg(all(target_os = "linux", target_pointer_width = "64"))]
    {
        #[repr(C)]
        struct Timespec {
            tv_sec: i64,
            tv_nsec: i64,
        }
        extern "C" {
            fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
        }
        const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
        let mut ts = Timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `ts` is a valid, writable timespec (64-bit time_t on the Linux targets built)
        if unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0 {
            return ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9;
        }
    }
    f64::NAN
}

/// Mean thread CPU seconds of `f` over `reps` runs after one warm-up run, and its last result.
pub fn timed<T>(reps: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut out = f();
    let c = thread_cpu_s();
    for _ in 0..reps {
        out = f();
    }
    ((thread_cpu_s() - c) / reps as f64, out)
}

/// Median thread CPU seconds of `a` and of `b` and the median of the ratios b / a over `reps`
/// alternating runs (after one warm-up of each), and their last results: on a shared machine
/// the load drifts, and alternating keeps a ratio's two runs under the same load.
pub fn paired<A, B>(reps: usize, mut a: impl FnMut() -> A, mut b: impl FnMut() -> B) -> (f64, f64, f64, A, B) {
    let (mut ra, mut rb) = (a(), b());
    let (mut ta, mut tb, mut ratio) = (vec![], vec![], vec![]);
    for _ in 0..reps {
        let c = thread_cpu_s();
        ra = a();
        let c2 = thread_cpu_s();
        rb = b();
        let c3 = thread_cpu_s();
        ta.push(c2 - c);
        tb.push(c3 - c2);
        ratio.push((c3 - c2) / (c2 - c));
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(ta), median(tb), median(ratio), ra, rb)
}
