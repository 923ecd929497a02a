//! Readers for real RGB-D frames in the encodings of public datasets (TUM, SUN RGB-D, NYU Depth v2).
//!
