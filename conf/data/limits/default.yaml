# What the archives of one download may expand to, all of them together (nested ones included):
# mmdelm.data.download.ExtractLimits, whose defaults these mirror (tests/data/test_download.py checks).
# The real release unpacks to 11-16 GB in about 4,200 members; its most compressible file, z.txt,
# deflates 43x (README, Data). An archive past a limit is refused, naming it and the member.
max_bytes: 68719476736  # 64 GiB of member content written
max_members: 50000      # files, folders and links
max_ratio: 200.0        # bytes written per byte of a zip member and of an archive (first MiB free)
