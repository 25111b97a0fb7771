//! Output buffers that rayon tasks write at disjoint indices (each task its own band of rows
//! or channels), shared by the conv kernels and the Winograd transforms.

/// A raw pointer that may cross rayon tasks writing disjoint ranges.
#[derive(Clone, Copy)]
pub(super) struct SendPtr(pub(super) *mut f32);
// SAFETY: every task writes a disjoint set of output elements (its band of rows of its
// groups' channels); the buffer outlives the parallel section.
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl SendPtr {
    /// The pointer (a method, so closures capture the wrapper, not the raw field).
    pub(super) fn get(self) -> *mut f32 {
        self.0
    }
}

/// A buffer that parallel tasks write at disjoint indices.
pub(super) struct SharedMut {
    ptr: SendPtr,
    len: usize,
}

impl SharedMut {
    /// Borrows `buf` for disjoint parallel writes.
    pub(super) fn new(buf: &mut [f32]) -> Self {
        Self {
            ptr: SendPtr(buf.as_mut_ptr()),
            len: buf.len(),
        }
    }

    /// The values `i .. i + len`, writable.
    ///
    /// # Safety
    /// No other task reads or writes those indices while the slice lives.
    #[allow(clippy::mut_from_ref)]
    pub(super) unsafe fn slice_mut(&self, i: usize, len: usize) -> &mut [f32] {
        assert!(i + len <= self.len, "shared slice inside the buffer");
        // SAFETY: in bounds (checked), exclusive by the caller's contract.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.get().add(i), len) }
    }
}
