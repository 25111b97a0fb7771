//! The process's heap, metered: a global allocator that counts live bytes, and their peak
//! while a fuzz run asks for it.
//!
//! `src/bin/bevheight-fuzz.rs` installs [`MeteredAllocator`] (the main binary does not, so
//! the node and the benchmarks never pay for the counting); it forwards to the system allocator
//! and counts the bytes live ([`live_bytes`], which the node's diagnostics report when the
//! meter is installed). While [`start`] has switched peak
//! metering on, it also keeps the high-water mark: the fuzz driver reads the peak of each case
//! ([`case_peak`]) against the target's stated bound. Cost: one relaxed atomic add per
//! allocation and free, and a `fetch_max` while metering.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicIsize, Ordering::Relaxed};

static METERING: AtomicBool = AtomicBool::new(false);
static INSTALLED: AtomicBool = AtomicBool::new(false);
// Signed: a free may be counted before its allocation on another thread.
static LIVE: AtomicIsize = AtomicIsize::new(0);
static PEAK: AtomicIsize = AtomicIsize::new(0);

/// The system allocator with an optional live/peak byte meter.
#[derive(Debug, Clone, Copy, Default)]
pub struct MeteredAllocator;

fn grow(bytes: usize) {
    if !INSTALLED.load(Relaxed) {
        INSTALLED.store(true, Relaxed);
    }
    let bytes = bytes as isize;
    let now = LIVE.fetch_add(bytes, Relaxed) + bytes;
    if METERING.load(Relaxed) {
        PEAK.fetch_max(now, Relaxed);
    }
}

fn shrink(bytes: usize) {
    LIVE.fetch_sub(bytes as isize, Relaxed);
}

// SAFETY: every call forwards to `System` with the caller's layout; the meter only counts.
unsafe impl GlobalAlloc for MeteredAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract is passed on unchanged.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grow(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grow(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as `alloc`.
        unsafe { System.dealloc(ptr, layout) };
        shrink(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as `alloc`.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            shrink(layout.size());
            grow(new_size);
        }
        p
    }
}

/// Whether this binary allocates through [`MeteredAllocator`] (else the meter reads 0).
pub fn installed() -> bool {
    // Any allocation after start-up sets the flag; make one.
    drop(std::hint::black_box(Box::new(0u8)));
    INSTALLED.load(Relaxed)
}

/// Bytes live on the heap now (0 without [`MeteredAllocator`]).
pub fn live_bytes() -> usize {
    LIVE.load(Relaxed).max(0) as usize
}

/// Switches peak metering on.
pub fn start() {
    PEAK.store(LIVE.load(Relaxed), Relaxed);
    METERING.store(true, Relaxed);
}

/// Switches peak metering off.
pub fn stop() {
    METERING.store(false, Relaxed);
}

/// Marks the start of a case: the peak is reset to the live count, which is returned.
pub fn case_start() -> isize {
    let live = LIVE.load(Relaxed);
    PEAK.store(live, Relaxed);
    live
}

/// Bytes allocated at the case's high-water mark beyond what was live at `base`.
pub fn case_peak(base: isize) -> usize {
    (PEAK.load(Relaxed) - base).max(0) as usize
}
