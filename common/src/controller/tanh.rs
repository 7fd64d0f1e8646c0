//! A fast, deterministic `tanh` in pure `f32` arithmetic. (In progress.)
