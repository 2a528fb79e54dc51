"""One thin parser per on-disk dataset format; each has ``detect(root)``, ``looked_for()`` and
``parse(root, *, intrinsics, trainskip, testskip, skip_missing) -> Scene`` (identity normalisation;
:func:`dfnet.data.loading.load_scene` attaches the real one)."""
