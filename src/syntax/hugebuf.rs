//! A fixed-size buffer on transparent huge pages.
//!
//! The perceptron tables are read at random: a parse touches ~70 hash
//! slots per transition, spread over a 64 MB table. On 4 KiB pages almost
//! every one of those reads also misses the TLB; on 2 MiB pages the whole
//! table needs 32 TLB entries. Buffers of at least 1 MiB are therefore
//! allocated 2 MiB-aligned (smaller ones 64-byte aligned) and, on Linux, marked `MADV_HUGEPAGE` before
//! they are first written (so the kernel backs them with huge pages where
//! its THP mode is `always` or `madvise`). Elsewhere, or when the kernel
//! declines, they are ordinary memory.

use std::alloc::{alloc, dealloc, handle_alloc_error, Layout};
use std::ops::{Deref, DerefMut};
use std::ptr::NonNull;

const HUGE: usize = 2 << 20;

/// A heap slice of `Copy` values, on huge pages when large.
pub struct HugeBuf<T: Copy> {
    ptr: NonNull<T>,
    len: usize,
    /// `None` for an empty buffer (nothing allocated).
    layout: Option<Layout>,
}

// SAFETY: HugeBuf owns its values like a Box<[T]>.
unsafe impl<T: Copy + Send> Send for HugeBuf<T> {}
// SAFETY: shared access only hands out &[T].
unsafe impl<T: Copy + Sync> Sync for HugeBuf<T> {}

impl<T: Copy> HugeBuf<T> {
    /// `len` copies of `value`.
    pub fn filled(len: usize, value: T) -> HugeBuf<T> {
        let bytes = len
            .checked_mul(size_of::<T>())
            .expect("buffer size overflows");
        if bytes == 0 {
            return HugeBuf {
                ptr: NonNull::dangling(),
                len,
                layout: None,
            };
        }
        let layout = if bytes >= HUGE / 2 {
            Layout::from_size_align(bytes.div_ceil(HUGE) * HUGE, HUGE)
        } else {
            Layout::from_size_align(bytes, align_of::<T>().max(64))
        }
        .expect("valid layout");
        // SAFETY: the layout has a non-zero size.
        let raw = unsafe { alloc(layout) };
        let Some(ptr) = NonNull::new(raw as *mut T) else {
            handle_alloc_error(layout)
        };
        #[cfg(target_os = "linux")]
        if layout.align() == HUGE {
            // SAFETY: the range is our own fresh, page-aligned allocation;
            // the advice is only a hint (its failure is harmless).
            unsafe {
                libc::madvise(raw as *mut libc::c_void, layout.size(), libc::MADV_HUGEPAGE);
            }
        }
        for i in 0..len {
            // SAFETY: i < len, inside the allocation, which is aligned for T.
            unsafe { ptr.as_ptr().add(i).write(value) };
        }
        HugeBuf {
            ptr,
            len,
            layout: Some(layout),
        }
    }

    /// A copy of `values`.
    pub fn from_slice(values: &[T]) -> HugeBuf<T> {
        match values.first() {
            None => HugeBuf::default(),
            Some(&v) => {
                let mut b = HugeBuf::filled(values.len(), v);
                b.copy_from_slice(values);
                b
            }
        }
    }
}

impl<T: Copy> Deref for HugeBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: ptr holds len initialised values (or is dangling with len
        // 0 for an empty buffer).
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Copy> DerefMut for HugeBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as in deref, and we hold the only reference.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Copy> Drop for HugeBuf<T> {
    fn drop(&mut self) {
        if let Some(layout) = self.layout {
            // SAFETY: allocated in `filled` with this layout.
            unsafe { dealloc(self.ptr.as_ptr() as *mut u8, layout) };
        }
    }
}

impl<T: Copy> Clone for HugeBuf<T> {
    fn clone(&self) -> HugeBuf<T> {
        HugeBuf::from_slice(self)
    }
}

impl<T: Copy> Default for HugeBuf<T> {
    fn default() -> HugeBuf<T> {
        HugeBuf {
            ptr: NonNull::dangling(),
            len: 0,
            layout: None,
        }
    }
}

impl<T: Copy + std::fmt::Debug> std::fmt::Debug for HugeBuf<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "HugeBuf(len {})", self.len)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_and_large_buffers_hold_their_values() {
        for n in [0usize, 1, 1000, 3 << 20] {
            let mut b = HugeBuf::filled(n, 7u32);
            assert_eq!(b.len(), n);
            assert!(b.iter().all(|&x| x == 7));
            if n > 0 {
                b[n - 1] = 9;
                let c = b.clone();
                assert_eq!(c[n - 1], 9);
                assert_eq!(&c[..], &b[..]);
            }
        }
        let s: Vec<u16> = (0..5000).collect();
        assert_eq!(&HugeBuf::from_slice(&s)[..], &s[..]);
        assert!(HugeBuf::<u8>::from_slice(&[]).is_empty());
    }
}
