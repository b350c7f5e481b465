//! Copies into the mapped upload buffer with streaming (non-temporal) stores.
//!
//! The host never reads that memory back, so a store need not first fetch the cache line it
//! overwrites: a destination that is not in cache (a ring slot last touched a batch ago) then
//! costs one memory transfer per line instead of two. Measured on lavapipe (2-core VM, 5 paired
//! runs of `vctx bench --backend gpu --pixels u8 --batch 16`): packing a 640x480 frame took
//! 0.041–0.057 ms (median 0.050) instead of 0.053–0.060 (0.059), a 320x240 one 0.011–0.015
//! (0.011) instead of 0.013–0.016 (0.014). Write-combined memory (a discrete GPU's upload heap)
//! takes such stores as it takes plain ones.

use wgpu::WriteOnly;

/// Copies `src` into `dst` (of the same length); call [`fence`] before the buffer is unmapped.
pub fn copy(mut dst: WriteOnly<'_, [u8]>, src: &[u8]) {
    assert_eq!(dst.len(), src.len(), "streamed copy of unequal lengths");
    #[cfg(target_arch = "x86_64")]
    {
        let p = dst.as_raw_element_ptr().as_ptr();
        // SAFETY: `dst` is valid for writes of `src.len()` bytes (WriteOnly's invariant, the
        // lengths are equal) and cannot overlap `src` (it is borrowed exclusively); SSE2 is part
        // of every x86_64 target.
        unsafe { x86::copy(p, src) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    dst.copy_from_slice(src);
}

/// Orders the streaming stores before the host's later stores (the unmap that hands the buffer to
/// the device).
pub fn fence() {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: SSE is part of every x86_64 target.
    unsafe {
        std::arch::x86_64::_mm_sfence()
    };
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::{__m128i, _mm_loadu_si128, _mm_stream_si128};

    /// Plain stores up to the first 16-byte boundary of `dst` and after the last, streaming
    /// 16-byte stores between.
    ///
    /// # Safety
    /// `dst` valid for writes of `src.len()` bytes, not overlapping `src`.
    pub unsafe fn copy(dst: *mut u8, src: &[u8]) {
        let n = src.len();
        let head = dst.align_offset(16).min(n);
        let body = (n - head) / 16 * 16;
        // SAFETY: every offset below is within `0..n` of both ranges (the caller's contract);
        // the streamed stores' addresses are 16-byte aligned (`head` aligns them).
        unsafe {
            std::ptr::copy_nonoverlapping(src.as_ptr(), dst, head);
            let mut i = head;
            while i < head + body {
                let v = _mm_loadu_si128(src.as_ptr().add(i).cast::<__m128i>());
                _mm_stream_si128(dst.add(i).cast::<__m128i>(), v);
                i += 16;
            }
            std::ptr::copy_nonoverlapping(src.as_ptr().add(i), dst.add(i), n - i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copies_every_length_at_every_alignment() {
        let src: Vec<u8> = (0..200u32).map(|i| (i * 37 + 11) as u8).collect();
        for at in 0..17 {
            for len in [0, 1, 15, 16, 17, 31, 32, 33, 63, 64, 65, 100, 183] {
                let mut buf = vec![0xAAu8; 220];
                copy(WriteOnly::from_mut(&mut buf[at..at + len]), &src[..len]);
                fence();
                assert_eq!(&buf[at..at + len], &src[..len], "at {at} len {len}");
                // Nothing outside the destination is touched.
                assert!(buf[..at].iter().chain(&buf[at + len..]).all(|&b| b == 0xAA));
            }
        }
    }
}
