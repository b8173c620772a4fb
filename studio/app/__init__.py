"""The guidance studio (Viser web app): `omniguide studio`."""
