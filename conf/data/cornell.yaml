# The real Cornell Grasping Dataset, downloaded from the original release. Add a sha256 to each
# entry to have the download verified.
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
