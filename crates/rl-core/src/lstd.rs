//! LSTD and LSTD-Q.
