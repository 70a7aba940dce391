//! Border handling shared by both convolution paths.
//!
//! Both paths extend the image by **reflection about the edge pixel centres**
//! (`-1 -> 1`, `w -> w - 2`, the `Border::Reflect` of `imaging::warp`), repeated as often
//! as needed when a kernel is wider than the image. Reflection keeps a smooth image
//! smooth across the edge, so a zero-mean band-pass filter gives little response there.

/// Maps an integer index into `0..n` by reflection about the edge pixel centres.
/// `n >= 1`.
#[inline]
pub(crate) fn reflect_index(i: isize, n: usize) -> usize {
    let last = n as isize - 1;
    if (0..=last).contains(&i) {
        return i as usize;
    }
    if last <= 0 {
        return 0;
    }
    let period = 2 * last;
    let mut k = i.rem_euclid(period);
    if k > last {
        k = period - k;
    }
    k as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflects_about_edge_centres_repeatedly() {
        assert_eq!(reflect_index(-1, 5), 1);
        assert_eq!(reflect_index(-4, 5), 4);
        assert_eq!(reflect_index(-5, 5), 3);
        assert_eq!(reflect_index(5, 5), 3);
        assert_eq!(reflect_index(9, 5), 1);
        assert_eq!(reflect_index(12, 5), 4);
        assert_eq!(reflect_index(7, 1), 0);
        assert_eq!(reflect_index(-3, 2), 1);
    }
}
