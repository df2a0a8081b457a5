//! Geometry core: 9D poses, Kabsch/Umeyama, pairwise scale calibration and N-hop RANSAC
//! (paper §3.4 and supplement Algorithm 1; SPEC §1, §8, §9).
