//! Numeric kernels: a scalar reference for each, AVX2+FMA and AVX-512 bodies, chosen once at run
//! time. Imports nothing of ours.
