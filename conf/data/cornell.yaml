# The real Cornell Grasping Dataset, downloaded from the original release (these URLs are the only
# copy of the list): ten dataNN.tar.gz archives (folders 01..10) and processedData.zip (z.txt,
# backgroundMapping.txt). Add a sha256 to an entry to have its download verified; each run records
# the archives' sha256 in data/raw/manifest.json under "archives".
defaults:
  - limits: default
  - _self_
source: cornell
path: null
urls:
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data01.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data02.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data03.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data04.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data05.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data06.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data07.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data08.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data09.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/temp/data10.tar.gz", sha256: null}
  - {url: "http://pr.cs.cornell.edu/grasping/rect_data/processedData.zip", sha256: null}
synthetic: null
