//! layoutd daemon library.
