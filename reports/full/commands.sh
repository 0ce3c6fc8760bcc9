# reports/full of 2026-12-24, as run (paths of this machine): bench/full.toml, every frame of A-E, road
# detection at 5 Hz (every second frame; 10 Hz measured at ~79 min on the timing cut, over the 60 min
# budget), the strided CNN mode, 3 workers on the 2 cores, an empty recording cache.
# Wall time 35 min 9 s including the report (GNU time; `bench full: ... done in 35 min 1 s`), float32
# matmul 133 GFLOP/s before and 90 after (numpy, 1024^2); nothing else ran but a few light edits.
# The 20 topologies are the Table I study's models (reports/table1/commands.sh: 200 steps each at
# 320x240, one training per topology, seed 7), read with --models-dir; models/default.pt is the shipped
# model (topo-5-3-16, stages (1) and (2) of its recipe, models/README.md). Code: commit 9ef82b0.
setsid nice -n -5 /usr/bin/time -v .venv/bin/roadpred bench --suite full --models-dir /work/data/table1_models \
  --out /work/data/s14/full --cache-dir /work/data/s14/cache_full
# then copied here; report.md rewritten by roadpred.bench.report.write_report after the same-topology
# Table I comparison was added (the results are the run's).
# sha256 of the models:
#   c9fa5171c5b77c23154ae026412a27f252a02de18ce98ebefb1ad6c4fcaa2553  topo-1-1-16.pt
#   aa83c9ceb90c61d1c5fe89126ef80de2ae9b7266504947d69a4edc06428f03c3  topo-1-1-32.pt
#   5290becf1f0bb22d1287fa8944a0876d81bda7fcc88194005c41c5ca48c4d846  topo-1-3-16.pt
#   4a395dacbd467196671f9d13471cdb834f82c7745dc0f7ec0e34c1895c8baffd  topo-1-3-32.pt
#   58dc2f6493189f3494643385fc092379f7defc2b218fd84823113b3c4b5e23e1  topo-2-1-16.pt
#   012d15677e040784b9f85059a535b347f9cf94b9266d689f097686dd854b158b  topo-2-1-32.pt
#   fc81f405034c779928445c06f01069b37874ea9cc19d1d07302b39519a4f927b  topo-2-3-16.pt
#   f70595af7770627d814fa1c73a2ae11bc68d138b6d8bd2835d0235e49fd10c4c  topo-2-3-32.pt
#   1302e25151dd0b0d8336ab8d5210069d1771ba4b4413e79fd4ce27dfc005d7cf  topo-3-1-16.pt
#   a4c605a817d519db2634e9cd4efc657d7c9e155dc69b28a56cb9f7769bd0e4b1  topo-3-1-32.pt
#   5a5f3e9e7f05baec892f4b92debad93370c7475a5123c03dae4b89bf81e29ace  topo-3-3-16.pt
#   898f84dc21d90ab126dc17c3e372825aa36ce83296eeaf53a5e77d2bd91fddfd  topo-3-3-32.pt
#   3875ff36421457d6cd82ebab532d164c5ff74ee02be61806764719713d193be1  topo-4-1-16.pt
#   b995dade45ee9882e6fdb844df50ec428deb78779b85ac1a9b960da47571abc9  topo-4-1-32.pt
#   db1f92eccc7c911764d03d87d26dabb73d4b9ab60d41743d04035cca1555fe50  topo-4-3-16.pt
#   10e3044a57b414df259a77603529a61454e6360ec04058a7725305b059a61f4f  topo-4-3-32.pt
#   d67c3d89a029fd6b290ea2c9cfa99a8986972a321bd13e211756e595ceff4f8b  topo-5-1-16.pt
#   c1651abf72cc0ac136b98ffc29d30558d219a98c11441b8dab319d27db341435  topo-5-1-32.pt
#   8d8246bbabca5e030771633136771745f48bbff4569f64791aaeecb57150b6a2  topo-5-3-16.pt
#   a9a12c969e031785db8da6714b7c1af387dcf2abbf532b40c2d305f7b8f8ef12  topo-5-3-32.pt
#   45bd725d3368cee78187df217ff561703d90d61078b9f3debf619ec333c01ee3  models/default.pt
