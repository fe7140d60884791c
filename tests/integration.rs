//! Physics verification of the kernel: one test binary (one link step on 2 cores).

mod integration {
    pub mod common;
    mod binary_impacts;
    mod conservation;
    mod friction;
    mod fuzz;
    mod mill_energy;
    mod performance;
    mod settled_charge;
}
