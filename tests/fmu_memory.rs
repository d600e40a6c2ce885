//! The FMUs' memory figure (fmu-src/README.md: about 19.7 kB per initialised RelayStation
//! instance) is what the allocator holds for one instance: a counting global allocator, the
//! bytes live after instantiate / initialise / 40 steps minus before (the process-wide design
//! cache warmed first by a whole instance's life). `instance_heap_bytes`, the estimate summed
//! from the parts' sizes that fmu_stress prints, is a lower bound of it.

use sdrelay::fmu::fmi3::api::*;
use sdrelay::fmu::models::specs::{canceller as cm, relay_station as rs};
use std::alloc::{GlobalAlloc, Layout, System};
use std::ffi::{c_char, c_void, CString};
use std::ptr::{null, null_mut};
use std::sync::atomic::{AtomicIsize, Ordering::Relaxed};

struct Counting;
static LIVE: AtomicIsize = AtomicIsize::new(0);

/// Counts `size` bytes for an allocation that succeeded.
fn counted(p: *mut u8, size: usize) -> *mut u8 {
    if !p.is_null() {
        LIVE.fetch_add(size as isize, Relaxed);
    }
    p
}

// SAFETY: every call is forwarded to the system allocator unchanged; only sizes are counted
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        counted(System.alloc(l), l.size())
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        counted(System.alloc_zeroed(l), l.size())
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l);
        LIVE.fetch_sub(l.size() as isize, Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = System.realloc(p, l, new);
        if !q.is_null() {
            LIVE.fetch_add(new as isize - l.size() as isize, Relaxed);
        }
        q
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

unsafe extern "C" fn silent(_: *mut c_void, _: i32, _: *const c_char, _: *const c_char) {}

/// An initialised Co-Simulation instance of `token` after 40 steps of h / 4 with the input pair
/// `inputs` driven.
unsafe fn running(token: &str, inputs: [u32; 2]) -> *mut c_void {
    let tok = CString::new(token).unwrap();
    let p = fmi3InstantiateCoSimulation(c"memory".as_ptr(), tok.as_ptr(), null(), 0, 0, 0, 0, null(), 0, null_mut(), Some(silent), null_mut());
    assert!(!p.is_null());
    assert_eq!(fmi3EnterInitializationMode(p, 0, 0.0, 0.0, 0, 0.0), 0);
    assert_eq!(fmi3ExitInitializationMode(p), 0);
    for k in 0..40 {
        let (mut a, mut b, mut c, mut l) = (0u8, 0u8, 0u8, 0.0);
        let v = [(0.3 * k as f64).sin(), 0.5];
        assert_eq!(fmi3SetFloat64(p, inputs.as_ptr(), 2, v.as_ptr(), 2), 0);
        assert_eq!(fmi3DoStep(p, k as f64 * 0.25, 0.25, 1, &mut a, &mut b, &mut c, &mut l), 0);
    }
    p
}

#[test]
fn instance_heap_bytes_is_what_the_allocator_holds() {
    for (token, inputs) in [(rs::SPEC.instantiation_token, [rs::V_I, rs::V_Q]), (cm::SPEC.instantiation_token, [cm::Y_I, cm::Y_Q])] {
        unsafe {
            fmi3FreeInstance(running(token, inputs));
            let before = LIVE.load(Relaxed);
            let p = running(token, inputs);
            let held = (LIVE.load(Relaxed) - before) as f64;
            let estimate = instance_heap_bytes(p) as f64;
            fmi3FreeInstance(p);
            eprintln!("{token}: allocator {held} bytes, instance_heap_bytes {estimate}");
            // measured 12 360 of 19 699 bytes (RelayStation), 1927 of 4275 (Canceller)
            assert!(estimate <= held && estimate > 0.4 * held, "{token}: instance_heap_bytes {estimate} against {held} bytes held");
            if token == rs::SPEC.instantiation_token {
                assert!((held / 19_699.0 - 1.0).abs() < 0.1, "RelayStation holds {held} bytes: fmu-src/README.md says 19.7 kB");
            }
        }
    }
}
