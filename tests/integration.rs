//! Physics verification of the kernel: one test binary (one link step on 2 cores).

mod integration {
    mod binary_impacts;
    pub mod common;
    mod conservation;
    mod contact_law;
    mod friction;
    mod fuzz;
    mod hertz_impacts;
    mod hertz_mill;
    mod hertz_oblique;
    mod lanes;
    mod liggghts_variants;
    mod mill_energy;
    mod performance;
    mod settle_at_rest;
    mod settled_charge;
    mod shear_stiffness;
    mod third_law;
    mod total_shear;
}
