"""The test's own view of the store (boto3, from the moto install): `list PREFIX` prints
"KEY LASTMODIFIED ETAG" per object; `get KEY FILE` downloads one. Bucket `lodestar`; the
endpoint and credentials come from the AWS_* environment, as for lodestar."""
import os
import sys

import boto3

s3 = boto3.client("s3", endpoint_url=os.environ["AWS_ENDPOINT"], region_name=os.environ["AWS_REGION"])
if sys.argv[1] == "list":
    pages = s3.get_paginator("list_objects_v2").paginate(Bucket="lodestar", Prefix=sys.argv[2])
    for page in pages:
        for o in page.get("Contents", []):
            print(o["Key"], o["LastModified"].isoformat(), o["ETag"])
elif sys.argv[1] == "get":
    s3.download_file("lodestar", sys.argv[2], sys.argv[3])
else:
    sys.exit(f"unknown command {sys.argv[1]}")
