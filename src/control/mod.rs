//! Sans-IO control core (being written).
