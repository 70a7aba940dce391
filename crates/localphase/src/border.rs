//! Border handling shared by both convolution paths.
//!
//! Both paths extend the image by **reflection about the edge pixel centres**
//! (`-1 -> 1`, `w -> w - 2`, the `Border::Reflect` of `imaging::warp`), repeated as often
//! as needed when a kernel is wider than the image. Reflection keeps a smooth image
//! smooth across the edge, so a zero-mean band-pass filter gives little response there.

/// Reflection about the edge pixel centres, shared with `imaging::warp`'s
/// `Border::Reflect`.
pub(crate) use imaging::warp::reflect_index;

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
