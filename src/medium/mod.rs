//! Voxel media.
