"""canhil's own drive profiles, one module each (see ``hil.wire.profile`` for the contract)."""
