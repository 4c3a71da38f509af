"""PI's GCS: a backend that drives a PI hexapod controller through PIPython, and an emulator of
the subset of GCS it uses, on qpucm's SpaceFAB model.

- :mod:`qpucm.geometry.hexapod_coordinates`: the hexapod's X Y Z U V W and the platform pose;
- :mod:`qpucm.gcs.emulator`: the emulated controller (not PI's firmware);
- :mod:`qpucm.gcs.server`: the emulator over TCP, bounded;
- :mod:`qpucm.gcs.backend`: :class:`~qpucm.gcs.backend.PIGCSDrive`, a drive over PIPython;
- :mod:`qpucm.gcs.cli`: ``qpucm serve --gcs`` and ``robot: {type: pi-gcs}``.

Nothing here imports PIPython until a backend connects.
"""
