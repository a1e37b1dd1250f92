//! Contacts: the persistent list, the forming/breaking rule, the neighbour search and the
//! dashpot laws (paper eqs. 1, 9).

mod law;
mod list;
mod local;

pub(crate) use law::forward_needs;
pub use law::{
    check_r_floor, AssemblyState, ContactGeometry, ContactLaw, Corrected, Exact, Needs, Raw,
    Tangential,
};
pub use list::{break_contacts, ContactList, ContactRule, NeighbourSearch, COINCIDENT_BRANCH};
pub(crate) use list::{
    break_contacts_images, normal_and_length, periodic_pairs, Periodicity, Periods,
};
pub use local::{lucy, lucy_inside, Local, LocalVariant};
