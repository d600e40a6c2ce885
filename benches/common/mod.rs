//! Timing helpers shared by the bench binaries: CPU time of the calling thread, so that the
//! figures hold on a machine shared with other jobs.

#![allow(dead_code)] // each bench uses the part it needs

/// CPU seconds the calling thread has run (Linux schedstat; NaN where it is not available).
pub fn thread_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|x| x.parse::<f64>().ok()))
        .map_or(f64::NAN, |ns| ns * 1e-9)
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
