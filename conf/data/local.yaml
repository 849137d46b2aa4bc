# A copy you already have: an archive (e.g. the Kaggle zip) or an extracted folder, any nesting.
# python -m stages.download data=local data.path=/path/to/cornell.zip
defaults:
  - limits: default
  - _self_
source: local
path: ???
urls: []
synthetic: null
