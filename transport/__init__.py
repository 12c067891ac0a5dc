"""Everything Zenoh: sessions, key expressions, message schemas and codec, the asyncio bridge, liveliness, fault injection. The only package that imports zenoh; may import control."""
