"""Drive profiles: one subpackage per drive protocol, each registered in the ``canhil.profiles`` group."""
