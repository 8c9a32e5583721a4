# deploy/docker-compose.yaml with its output on an S3-compatible server in a container of its
# own (moto's server, image uop-farm-s3:dev from deploy/test/build-image.sh), for the container
# tests:
#   UOP_OUT=s3://uop/run-1 docker-compose -f deploy/docker-compose.yaml \
#     -f deploy/test/compose.s3.yaml up
# The bucket must exist before the workers publish (the test creates it through UOP_S3_PORT).
services:
  s3:
    image: ${UOP_S3_IMAGE:-uop-farm-s3:dev}
    ports:
      - "127.0.0.1:${UOP_S3_PORT:-5000}:5000"
    user: "10001:10001"
    read_only: true
    tmpfs:
      - /tmp
    cap_drop: [ALL]
    security_opt: ["no-new-privileges:true"]

  coordinator:
    environment: &s3
      AWS_ENDPOINT_URL: http://s3:5000
      AWS_ALLOW_HTTP: "true"
      AWS_REGION: us-east-1
      AWS_ACCESS_KEY_ID: test
      AWS_SECRET_ACCESS_KEY: test
    depends_on:
      - s3

  worker:
    environment: *s3
