//! placeholder: see issue notes
