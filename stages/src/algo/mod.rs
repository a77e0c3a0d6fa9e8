//! Numerical algorithms as free functions over explicit inputs. Pure: no IO, no params parsing.

pub mod dtw;
pub mod synth;
