//! Experiments on the transport and the renders that are not renders themselves: the slab
//! (the flat-stack validation against adding–doubling and the peers).
pub mod slab;
